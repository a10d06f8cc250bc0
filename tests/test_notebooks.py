"""The executed notebooks of notebooks/ (quickstart, results, composing with TorchRL): each is
stored executed, without errors, and still runs from top to bottom (shortened with
LRGP_NOTEBOOK_EPISODES) against the current code."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
NAMES = ["quickstart", "compose_with_torchrl", "results"]


def test_the_design_cards_notebooks_exist():
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_notebook_is_stored_executed_without_errors(name):
    nb = json.loads((NOTEBOOKS / f"{name}.ipynb").read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code, "a notebook without code"
    assert [c["execution_count"] for c in code] == list(range(1, len(code) + 1)), \
        "not executed top to bottom in one kernel: python scripts/run_notebooks.py"
    errors = [o for c in code for o in c["outputs"] if o["output_type"] == "error"]
    assert not errors, errors[0].get("evalue")
    assert any(c["outputs"] for c in code)


@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs(name, monkeypatch):
    import nbformat  # the test extra installs nbclient and ipykernel

    spec = importlib.util.spec_from_file_location("run_notebooks", ROOT / "scripts" / "run_notebooks.py")
    run_notebooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(run_notebooks)
    monkeypatch.setenv("LRGP_NOTEBOOK_EPISODES", "24")  # the kernel inherits the environment
    monkeypatch.setenv("RL_LOGGING_LEVEL", "WARNING")
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
    run_notebooks.execute(nb, NOTEBOOKS, timeout=300)  # as scripts/run_notebooks.py runs them, not written back
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any(o.output_type in ("stream", "execute_result", "display_data") for o in outputs)
