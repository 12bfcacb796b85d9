"""Plot the scaling tables printed by benchmarks/extract.py (its Markdown output).

    python benchmarks/extract.py > out.md
    python benchmarks/plot_scaling.py out.md docs/figures/scaling.png
"""

from __future__ import annotations

import re
import sys
from pathlib import Path


def _table(text: str, header_start: str) -> list[list[str]]:
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(header_start))
    rows = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def main(src: str, out: str) -> int:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    text = Path(src).read_text()
    pts = _table(text, "| points |")
    res = _table(text, "| r | weights |")
    be = _table(text, "| model | r | occupied cubes |")
    fig = Figure(figsize=(15, 4.5))
    FigureCanvasAgg(fig)
    a, b, c = fig.subplots(1, 3)
    n = [int(r[0]) for r in pts]
    a.loglog(n, [float(r[1]) for r in pts], "o-", label="whole extract, subsampled to 16384")
    a.loglog(n, [float(r[4]) for r in pts], "s-", label="whole extract, --points N")
    a.loglog(n, [float(r[5]) for r in pts], "^--", label="network only, --points N")
    a.set_xlabel("points in the scan")
    a.set_ylabel("seconds")
    a.legend(fontsize=8)
    a.set_title("extract vs point count (32^3)")
    b.plot([int(r[0]) for r in res], [float(r[2]) for r in res], "o-")
    b.set_xlabel("resolution r")
    b.set_ylabel("network seconds (16384 points)")
    b.set_title("network vs resolution (sparse)")
    c.plot([int(r[2]) for r in be], [float(r[3]) for r in be], "o")
    c.set_xlabel("occupied cubes")
    c.set_ylabel("back-end seconds")
    c.set_title("back end vs occupied cubes (GT grids, r 32/64/128)")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3 or not re.search(r"\.png$", sys.argv[2]):
        sys.exit("usage: plot_scaling.py EXTRACT_OUTPUT.md OUT.png")
    sys.exit(main(sys.argv[1], sys.argv[2]))
