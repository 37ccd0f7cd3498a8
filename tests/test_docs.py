"""The README documents what the code does: every parameter, and the test command CI runs."""

import re

from ebapf_sim.controllers import controller_class, controller_names, param_names
from ebapf_sim.episode import SimParams
from tests.conftest import ROOT

README = (ROOT / "README.md").read_text()


def test_every_parameter_is_documented_with_its_default():
    classes = [SimParams] + [controller_class(n).Params for n in controller_names()]
    for cls in classes:
        inst = cls()
        for name in param_names(cls):
            row = f"| `{name}` | `{getattr(inst, name)!r}` |"
            assert row in README, f"README lacks the row for {cls.__name__}.{name} (run tools/param_table.py)"


def test_the_parameter_tables_are_the_generated_ones_verbatim():
    """Not only every row: nothing stale or stray between them either (a leftover line once sat under apf's)."""
    import subprocess
    import sys

    tables = subprocess.run([sys.executable, str(ROOT / "tools" / "param_table.py")], capture_output=True, text=True,
                            check=True, cwd=ROOT).stdout.strip()
    assert tables in README, "README's parameter tables differ from tools/param_table.py's output"


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    block = README.split("## Quick start", 1)[1].split("```", 2)[1]
    commands = [line for line in block.splitlines() if line.strip() and not line.startswith("#")]
    test_cmd = next(c for c in commands if "pytest" in c)
    assert test_cmd.strip() in ci
    assert re.search(r"ebapf run worlds/paper_wall_gap\.toml", block)


def test_readme_lists_every_limit():
    from ebapf_sim.limits import LIMITS, limits_markdown

    assert limits_markdown() in README, "README's Limits table is stale (run python tools/param_table.py --limits)"
    assert all(f"| `{key}` |" in README for key in LIMITS)


def test_ci_installs_the_pinned_versions():
    import tomllib

    ci = (ROOT / ".ci" / "run").read_text()
    assert "-c .ci/constraints.txt" in ci
    pins = {}
    for line in (ROOT / ".ci" / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, sep, version = line.partition("==")
            assert sep and version, f"not an exact pin: {line}"
            pins[name.lower().replace("_", "-")] = version
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = list(project["dependencies"]) + [d for extra, deps in project["optional-dependencies"].items()
                                                if extra != "ray" for d in deps]
    names = {re.split(r"[<>=!~\[ ;]", d, maxsplit=1)[0].lower().replace("_", "-") for d in declared}
    assert not names - set(pins), f"dependencies without a pin in .ci/constraints.txt: {sorted(names - set(pins))}"
