"""Print the parameter tables of the README from the code (names, defaults, docstring meanings).

    python tools/param_table.py > params.md
    python tools/param_table.py --limits      # the README's "Limits" table (ebapf_sim.limits.LIMITS)

Meanings come from the ``Attributes:`` sections of the parameter dataclasses' docstrings (a
subclass inherits its parent's entries), so the README cannot drift from the code silently:
``tests/test_docs.py`` checks that every parameter is in the README. A parameter with an accepted
alias (:data:`ebapf_sim.controllers.PARAM_ALIASES`, e.g. the paper's ``R``) says so in its meaning.
"""

from __future__ import annotations

import dataclasses
import re

from _args import ArgumentParser

from ebapf_sim.controllers import PARAM_ALIASES, controller_class, controller_names
from ebapf_sim.episode import SimParams
from ebapf_sim.limits import limits_markdown


def meanings(cls: type) -> dict[str, str]:
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        doc = klass.__dict__.get("__doc__") or ""
        if "Attributes:" not in doc:
            continue
        body = doc.split("Attributes:", 1)[1]
        name = None
        for line in body.splitlines():
            m = re.match(r"^\s{8}(\w+):\s*(.*)$", line)
            if m:
                name = m.group(1)
                out[name] = m.group(2).strip()
            elif name and line.strip() and re.match(r"^\s{12,}", line):
                out[name] += " " + line.strip()
            elif not line.strip():
                name = None
    return out


def table(cls: type, names: list[str] | None = None) -> str:
    inst = cls()
    mean = meanings(cls)
    alias = {name: a for a, name in PARAM_ALIASES.items()}
    rows = ["| parameter | default | meaning |", "|---|---|---|"]
    for f in dataclasses.fields(cls):
        if names is not None and f.name not in names:
            continue
        text = mean.get(f.name, "").replace("|", "/").replace("``", "`")
        if f.name in alias:
            text += f" Alias: `{alias[f.name]}`."
        rows.append(f"| `{f.name}` | `{getattr(inst, f.name)!r}` | {text} |")
    return "\n".join(rows)


def _names(controller: str) -> list[str]:
    return [f.name for f in dataclasses.fields(controller_class(controller).Params)]


def main() -> None:
    print("#### Simulation (every controller)\n")
    print(table(SimParams))
    seen: set[str] = {f.name for f in dataclasses.fields(SimParams)}
    printed: dict[type, str] = {}
    for name in controller_names():
        cls = controller_class(name)
        if cls.Params in printed:
            print(f"\n#### `{name}`: the same parameters as `{printed[cls.Params]}`")
            continue
        fields = [f.name for f in dataclasses.fields(cls.Params)]
        base = [f for f in fields if f not in seen or name == "apf"]
        own = [f for f in fields if f in base or f == "max_equilibria"]
        print(f"\n#### `{name}` ({cls.__doc__.strip().splitlines()[0]})\n")
        if name != "apf":  # described against the printed controller it shares the most parameters with
            ref = max(printed.values(), key=lambda n: len(set(fields) & set(_names(n))))
            missing = [f for f in _names(ref) if f not in fields]
            but = f" except {', '.join(f'`{f}`' for f in missing)}" if missing else ""
            print(f"All of `{ref}`'s parameters{but}, with these added or changed:\n")
        print(table(cls.Params, own))
        printed[cls.Params] = name
        seen |= set(fields)


if __name__ == "__main__":
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limits", action="store_true", help='print the README\'s "Limits" table instead')
    if ap.parse_args().limits:
        print(limits_markdown())
    else:
        main()
