"""Run every benchmark (``make bench`` / ``python -m bench [NAME ...]``).

Each ``bench/bench_<area>.py`` exposes ``main(argv)``; results land in
``bench/results/<area>.json`` and their tables are summarised in BENCHMARKS.md.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path

import bench

HERE = Path(__file__).resolve().parent
ORDER = ["register", "rasterize", "planner", "navigation", "digging", "excavation", "outputs"]  # pipeline order of the sections in BENCHMARKS.md
HEADER = """# Benchmarks

Every benchmark compares side by side, in one run on the same input, against a peer
(bare KISS-ICP, GDAL's `gdal_grid` and the bare LAZ decode, the zig-zag baseline and the
paper's tables). Run them all with `make bench` (`python -m bench`; one with
`python -m bench rasterize`; `--full` for the issue's sizes). Each writes
`bench/results/<area>.json` and its section `bench/<area>.md`; this file is those sections,
collected. Machine: the project's 2-core, 24 GiB x86_64 machine; no timing is asserted in tests.
"""


def collect() -> Path:
    """Rebuild BENCHMARKS.md from the per-area sections the benchmarks wrote."""
    sections = sorted(HERE.glob("*.md"), key=lambda p: (ORDER.index(p.stem) if p.stem in ORDER else len(ORDER), p.stem))
    text = HEADER + "".join("\n" + p.read_text(encoding="utf-8").strip() + "\n" for p in sections)
    out = HERE.parent / "BENCHMARKS.md"
    out.write_text(text, encoding="utf-8")
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    names = sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if m.name.startswith("bench_"))
    wanted = [a for a in argv if not a.startswith("-")]
    flags = [a for a in argv if a.startswith("-")]
    if wanted:
        names = [n for n in names if n in wanted or n.removeprefix("bench_") in wanted]
    status = 0
    for name in names:
        print(f"== {name} ==", flush=True)
        mod = importlib.import_module(f"bench.{name}")
        status |= int(mod.main(flags) or 0)
    print(f"wrote {collect()}")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
