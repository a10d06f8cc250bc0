"""The README's test command is exactly what CI runs."""
import re
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", readme, flags=re.S)
    test_cmds = [line for b in blocks for line in b.splitlines() if "pytest" in line]
    assert len(test_cmds) >= 1
    ci_lines = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if "pytest" in ln]
    assert ci_lines == [test_cmds[0]]


def test_readme_python_example_runs():
    """The README's code example, with a smaller budget: 160 steps per env, past FourRooms'
    time limit of 120, so every env finishes an episode and HER writes it whatever the random
    actions were (with 64 steps per env the buffer stayed empty unless an env reached its goal
    by chance, which depended on the global RNG state the earlier tests left)."""
    readme = (ROOT / "README.md").read_text()
    code = re.findall(r"```python\n(.*?)```", readme, flags=re.S)[0]
    small = code.replace("total_frames=102_400", "total_frames=2560").replace("500_000", "5000")
    assert small != code
    torch.manual_seed(0)
    scope: dict = {}
    exec(compile(small, "README.md", "exec"), scope)
    # every env wrote at least one finished episode (originals + relabelled copies)
    assert len(scope["rb"]) >= 2 * 16
    assert bool(scope["rb"][:]["relabelled"].any())


def test_the_design_docs_module_map_matches_the_package():
    """docs/design.md's "Which module owns which idea" names every public module of the package
    (not ``__init__`` or ``_private`` ones), and every module it names exists."""
    design = (ROOT / "docs" / "design.md").read_text()
    table = design.split("## Which module owns which idea", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    named = set()
    for row in rows:
        cell = row.split("|")[1]
        paths = re.findall(r"`([^`]+\.py)`", cell)
        folder = ""
        for p in paths:  # "`training/metrics.py`, `run_files.py`": later names share the first one's folder
            if "/" in p:
                folder = p.rsplit("/", 1)[0] + "/"
                named.add(p if p.startswith("lrgp_torchrl/") else "lrgp_torchrl/" + p)
            else:
                named.add("lrgp_torchrl/" + folder + p)
    package = {str(p.relative_to(ROOT)) for p in (ROOT / "lrgp_torchrl").rglob("*.py")
               if not p.name.startswith("_")}
    assert sorted(package - named) == [], "modules missing from docs/design.md's map"
    assert sorted(named - package) == [], "docs/design.md's map names modules that do not exist"
