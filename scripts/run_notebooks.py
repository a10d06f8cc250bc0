"""Execute the notebooks of notebooks/ in place, top to bottom, each in a fresh kernel, so that the
stored outputs are those of the current code (tests/test_notebooks.py checks that they are stored
executed and that they still run).

    python scripts/run_notebooks.py                              # all of notebooks/*.ipynb
    python scripts/run_notebooks.py notebooks/quickstart.ipynb

Needs nbclient and ipykernel (both in the ``.[test]`` extra).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def execute(nb, cwd: Path, timeout: int = 1800):
    """Execute the notebook ``nb`` (an ``nbformat`` node, changed in place) in a fresh
    ``python3`` kernel whose working directory is ``cwd``."""
    from nbclient import NotebookClient

    NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}).execute()
    return nb


def run_notebook(path: Path, timeout: int = 1800) -> float:
    """Execute ``path`` with its own folder as the working directory and write it back; returns
    the seconds it took."""
    import nbformat

    nb = nbformat.read(path, as_version=4)
    t = time.perf_counter()
    execute(nb, path.parent, timeout)
    nbformat.write(nb, path)
    return time.perf_counter() - t


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("notebooks", nargs="*", type=Path, help="default: every notebook in notebooks/")
    p.add_argument("--timeout", type=int, default=1800, help="seconds per cell")
    args = p.parse_args(argv)
    paths = args.notebooks or sorted((ROOT / "notebooks").glob("*.ipynb"))
    missing = [str(x) for x in paths if not x.is_file()]
    if missing:
        print(f"error: no such notebook: {', '.join(missing)}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"{path}: {run_notebook(path.resolve(), args.timeout):.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
