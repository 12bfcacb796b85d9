"""Data-parallel training steps on one machine: helper processes share a batch's items.

A training step is the mean of per-item gradients (``train``: each item's loss over the
batch size, back-propagated in turn). On a CPU of few cores one process running torch's
threads leaves much of the machine idle (the sparse network's gathers, the neighbour search
and autograd's bookkeeping run on one thread), while two single-threaded processes each
computing one item's gradient keep both cores busy. ``GradientHelpers`` starts ``procs - 1``
helper processes that hold the model's parameters in shared memory (the main process's own
tensors: an optimizer step there is what they compute the next gradients on), each loading
and augmenting its own items from the dataset (an item's augmentation is a function of the
seed, the epoch and its index, so it does not depend on which process draws it), and adds
their gradients to the main process's. The result is the single-process step's, up to the
order of float additions.
"""

from __future__ import annotations

import signal

import torch

__all__ = ["GradientHelpers", "split_batch"]

# a helper killed (a signal to the process group, the OOM killer) ends the run as an
# interrupted one, with its checkpoint: the step it was part of is not taken
_STOPPED = "a training helper process stopped"


def split_batch(indices: list[int], procs: int) -> list[list[int]]:
    """The items of one batch per process: process j takes ``indices[j::procs]`` (the main
    process is 0, so it always has one where the batch has any)."""
    return [list(indices[j::procs]) for j in range(procs)]


def _helper(conn, model, dataset, grads, threads: int, weights, low: bool) -> None:
    """A helper process: says ``"ready"``, then on ``(epoch, indices, scale)`` puts the
    gradient of ``scale`` times the sum of the items' losses into ``grads`` and answers
    ``(parts per item, finite)``; ``None`` ends it."""
    from .loss import forward_loss

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process stops the run
    torch.set_num_threads(int(threads))
    params = list(model.parameters())
    dev = torch.device("cpu")
    model.train()
    conn.send("ready")
    while True:
        msg = conn.recv()
        if msg is None:
            return
        epoch, indices, scale = msg
        dataset.set_epoch(epoch)
        for p in params:
            p.grad = None
        parts, finite = [], True
        for i in indices:
            _, loss, item_parts = forward_loss(model, dataset[i], weights, dev, low=low)
            if not torch.isfinite(loss):
                finite = False
                break
            (loss * scale).backward()
            parts.append(item_parts)
        with torch.no_grad():
            for g, p in zip(grads, params, strict=True):
                if p.grad is None:
                    g.zero_()
                else:
                    g.copy_(p.grad)
        for p in params:
            p.grad = None
        conn.send((parts, finite))


class GradientHelpers:
    """``procs - 1`` helper processes computing gradients on ``model``'s shared weights.

    Args:
        model: the NerveNet being trained (CPU); its parameters are moved to shared memory.
        dataset: the training ``NerveDataset`` (each helper gets a copy).
        procs: processes in all, the main one included (>= 2).
        threads: torch threads per helper.
        weights: the loss weights; low: bfloat16 autocast forward.

    Use ``start`` with the helpers' shares of a batch, compute the main process's share,
    then ``finish`` (adds the helpers' gradients to the parameters'); ``close`` at the end.
    """

    def __init__(self, model, dataset, procs: int, threads: int, weights, low: bool):
        import multiprocessing as mp

        model.share_memory()
        ctx = mp.get_context("spawn")  # fork after torch's thread pools can hang
        self.params = list(model.parameters())
        self.grads, self.conns, self.procs = [], [], []
        for _ in range(int(procs) - 1):
            grads = [torch.zeros_like(p).share_memory_() for p in self.params]
            here, there = ctx.Pipe()
            proc = ctx.Process(target=_helper, daemon=True,
                               args=(there, model, dataset, grads, threads, weights, low))
            proc.start()
            there.close()
            self.grads.append(grads)
            self.conns.append(here)
            self.procs.append(proc)
        for conn in self.conns:  # started (torch imported): the first step is a step
            if conn.recv() != "ready":  # pragma: no cover - the protocol's first message
                raise RuntimeError("a training helper process did not start")

    def start(self, epoch: int, shares: list[list[int]], scale: float) -> None:
        """Send each helper its items of the step (``shares[j]`` to helper j)."""
        for conn, share in zip(self.conns, shares, strict=True):
            try:
                conn.send((int(epoch), list(share), float(scale)))
            except (ConnectionError, EOFError):  # BrokenPipeError among them
                # the helper died between steps (the same signal may still be pending in
                # this process, and would be lost once training restores its handler)
                raise KeyboardInterrupt(_STOPPED) from None

    def finish(self) -> tuple[list[dict], bool]:
        """Wait for the helpers; add their gradients to the parameters'. Returns (the loss
        parts of their items, whether every loss was finite)."""
        parts, finite = [], True
        for conn, grads in zip(self.conns, self.grads, strict=True):
            try:
                got, ok = conn.recv()
            except (EOFError, ConnectionError):
                raise KeyboardInterrupt(_STOPPED) from None
            parts.extend(got)
            finite = finite and ok
            with torch.no_grad():
                for p, g in zip(self.params, grads, strict=True):
                    if p.grad is None:
                        p.grad = g.clone()
                    else:
                        p.grad += g
        return parts, finite

    def close(self) -> None:
        for conn in self.conns:
            try:
                conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for proc in self.procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
                proc.join()
