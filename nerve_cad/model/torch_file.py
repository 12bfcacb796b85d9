"""Read a ``torch.save`` file into numpy arrays, without importing torch.

A torch file is a zip archive: ``<prefix>/data.pkl`` pickles the saved object, and each
tensor's storage lies raw in ``<prefix>/data/<key>`` (little-endian, the byte order the
archive records). The pickle names a few torch functions and classes; this reader maps those
it knows (tensor rebuilds, typed storages, ``OrderedDict``) onto numpy and refuses every other
global, as ``torch.load(weights_only=True)`` does. It reads nerve-cad's own model files
(written by ``checkpoint``), so that inference (``infer``) needs numpy only: importing
torch takes longer than the whole network run of ``extract``.
"""

from __future__ import annotations

import collections
import os
import pickle
import zipfile

import numpy as np

__all__ = ["TorchFileError", "read_torch_file"]


class TorchFileError(ValueError):
    """The file is not a torch file this reader can map onto numpy (one line)."""


#: Storage classes -> numpy dtype (bfloat16 is read as its 16 upper float32 bits).
_STORAGES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "BFloat16Storage": "bfloat16",
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


class _StorageType:
    def __init__(self, name: str):
        self.name = name


def _rebuild_tensor(storage, offset, size, stride, *_):
    """A tensor as a numpy array (a copy) of its storage's elements at ``offset``, with
    torch's element strides."""
    flat = storage[offset:]
    if not size:
        return flat[:1].reshape(()).copy()
    itemsize = flat.dtype.itemsize
    view = np.lib.stride_tricks.as_strided(flat, shape=tuple(size),
                                           strides=tuple(s * itemsize for s in stride))
    return np.array(view)


def _ordered_dict(*args):
    return collections.OrderedDict(*args)


_GLOBALS = {
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor,
    ("collections", "OrderedDict"): _ordered_dict,
    **{("torch", name): _StorageType(name) for name in _STORAGES},
}


class _Unpickler(pickle.Unpickler):
    def __init__(self, fh, archive: zipfile.ZipFile, prefix: str):
        super().__init__(fh)
        self.archive, self.prefix = archive, prefix
        self.storages: dict[str, np.ndarray] = {}

    def find_class(self, module, name):
        try:
            return _GLOBALS[(module, name)]
        except KeyError:
            raise TorchFileError(f"holds a {module}.{name}, not plain tensors and "
                                 "containers") from None

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) >= 3 and pid[0] == "storage"
                and isinstance(pid[1], _StorageType)):
            raise TorchFileError(f"unknown persistent record {str(pid)[:60]}")
        kind, key = pid[1].name, str(pid[2])
        if key not in self.storages:
            try:
                raw = self.archive.read(f"{self.prefix}/data/{key}")
            except KeyError:
                raise TorchFileError(f"storage {key} is missing from the archive") from None
            dtype = _STORAGES[kind]
            if dtype == "bfloat16":
                bits = np.frombuffer(raw, "<u2").astype(np.uint32) << 16
                array = bits.view(np.float32)
            else:
                array = np.frombuffer(raw, np.dtype(dtype).newbyteorder("<"))
            self.storages[key] = array
        return self.storages[key]


def read_torch_file(path: str | os.PathLike):
    """The object a ``torch.save`` file holds, its tensors as numpy arrays.

    Raises:
        TorchFileError: not a zip-format torch file, a big-endian one, or one that pickles
            anything but tensors, containers and plain values.
    """
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as err:
        raise TorchFileError(f"not a torch file ({err})") from None
    with archive:
        pickles = [n for n in archive.namelist() if n.endswith("/data.pkl")]
        if len(pickles) != 1:
            raise TorchFileError("not a torch file (no data.pkl in the archive)")
        prefix = pickles[0][: -len("/data.pkl")]
        order = f"{prefix}/byteorder"
        if order in archive.namelist() and archive.read(order).strip() != b"little":
            raise TorchFileError("a big-endian torch file; re-save it on this machine")
        with archive.open(pickles[0]) as fh:
            try:
                return _Unpickler(fh, archive, prefix).load()
            except TorchFileError:
                raise
            except (pickle.UnpicklingError, EOFError, ValueError, TypeError) as err:
                raise TorchFileError(f"unreadable pickle in the torch file ({err})") from None
