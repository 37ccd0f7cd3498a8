"""The layer rules, read from every module's imports (the AST): they hold with or without ruff.

ruff's ``banned-api`` (pyproject.toml) gives the same rules as lint errors while editing; this test
is the complete statement, and it also sees imports inside functions and ``TYPE_CHECKING`` blocks.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import ROOT

HOMES = {
    "pymunk": ("ebapf_sim/physics.py",),
    "rerun": ("ebapf_sim/recording/",),
    "typer": ("ebapf_sim/cli/",),
    "rich": ("ebapf_sim/cli/",),
    "click": ("ebapf_sim/cli/",),
    "gymnasium": ("ebapf_sim/gym/",),
}
"""A third-party module and the only package paths that may import it (a trailing ``/``: a whole folder)."""

NOWHERE = ("random",)
"""Never imported, in the package, the tests or the tools (randomness is an explicit numpy Generator)."""

CONTROLLERS_MAY_IMPORT = ("controllers", "field", "geometry", "grid", "limits", "planning", "sensors", "types",
                          "validate")
"""The only ``ebapf_sim`` modules a controller may import: the map, the field and plain records."""

RECORDING_MAY_NOT_IMPORT = ("controllers", "episode", "physics", "cli", "bench")
"""The recorder receives plain records; it knows nothing of who produced them."""


def imports_of(source: str, module: str) -> set[str]:
    """Every module ``source`` (the text of the dotted ``module``) imports, absolute, anywhere in the file."""
    package = module.split(".")[:-1]  # for a package's __init__ too: "a.b.__init__" -> a.b
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                found.add(".".join([*base, node.module] if node.module else base))
            else:
                found.add(node.module or "")
    return found


def violations(path: str, source: str) -> list[str]:
    """The layer rules ``source`` (at ``path``, relative to the checkout) breaks, one line each."""
    module = path.removesuffix(".py").replace("/", ".")
    out = []
    for name in sorted(imports_of(source, module)):
        top = name.split(".")[0]
        if top in NOWHERE:
            out.append(f"{path}: imports {name} (never allowed)")
        if top == "tests" and not path.startswith("tests/"):
            out.append(f"{path}: imports {name} (the package and tools never import tests/; see ebapf_sim.testing)")
        if not path.startswith("ebapf_sim/"):
            continue
        homes = HOMES.get(top)
        if homes is not None and not any(path == h or (h.endswith("/") and path.startswith(h)) for h in homes):
            out.append(f"{path}: imports {name} (only {', '.join(homes)} may)")
        ours = name.split(".")[1] if top == "ebapf_sim" and "." in name else None
        if path.startswith("ebapf_sim/controllers/") and ours is not None and ours not in CONTROLLERS_MAY_IMPORT:
            out.append(f"{path}: imports {name} (a controller imports only {', '.join(CONTROLLERS_MAY_IMPORT)})")
        if path.startswith("ebapf_sim/recording/") and ours in RECORDING_MAY_NOT_IMPORT:
            out.append(f"{path}: imports {name} (the recorder receives plain records)")
    return out


def _sources() -> list[Path]:
    return sorted(p for d in ("ebapf_sim", "tests", "tools") for p in (ROOT / d).rglob("*.py"))


def test_every_module_keeps_the_layer_rules():
    files = _sources()
    assert len(files) > 50 and any(p.name == "physics.py" for p in files)
    broken = [v for p in files for v in violations(p.relative_to(ROOT).as_posix(), p.read_text())]
    assert not broken, "\n".join(broken)


@pytest.mark.parametrize(("path", "source", "expected"), [
    ("ebapf_sim/controllers/x.py", "import pymunk\n", "imports pymunk (only ebapf_sim/physics.py may)"),
    ("ebapf_sim/field.py", "def f():\n    from rerun.chunk import RrdReader\n", "imports rerun.chunk (only"),
    ("ebapf_sim/world/spec.py", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import typer\n",
     "imports typer (only ebapf_sim/cli/ may)"),
    ("ebapf_sim/controllers/x.py", "from ..physics import Simulation\n", "imports ebapf_sim.physics (a controller"),
    ("ebapf_sim/controllers/x.py", "from ebapf_sim.episode import Episode\n", "imports ebapf_sim.episode"),
    ("ebapf_sim/recording/x.py", "from ebapf_sim.controllers import apf\n", "receives plain records"),
    ("tools/x.py", "from tests.test_goldens import CASES\n", "imports tests.test_goldens (the package and tools"),
    ("tests/test_x.py", "import random\n", "imports random (never allowed)"),
])
def test_the_checker_sees_each_kind_of_violation(path, source, expected):
    found = violations(path, source)
    assert len(found) == 1 and expected in found[0], found


@pytest.mark.parametrize(("path", "source"), [
    ("ebapf_sim/physics.py", "import pymunk\n"),
    ("ebapf_sim/recording/buffer.py", "import rerun as rr\nfrom rerun.chunk import RrdReader\n"),
    ("ebapf_sim/cli/run.py", "import typer\nfrom rich.table import Table\n"),
    ("ebapf_sim/controllers/x.py", "from ebapf_sim.field import PotentialField\nfrom . import registry\n"),
    ("tests/test_x.py", "from tests.conftest import ROOT\nimport rerun\n"),
])
def test_the_checker_allows_each_layer_its_own_imports(path, source):
    assert violations(path, source) == []
