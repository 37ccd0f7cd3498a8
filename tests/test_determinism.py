"""Every registered controller keeps its contract and is deterministic, also in a fresh interpreter."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from ebapf_sim.controllers import ApfController, EbapfController, controller_names, register
from ebapf_sim.controllers import registry as _registry
from ebapf_sim.testing import ControllerCheckError, check_controller, rollout
from tests.conftest import ROOT


@pytest.mark.parametrize("name", controller_names())
def test_check_controller(name):
    result = check_controller(name)
    assert result["controller"] == name
    assert result["outcome"] in ("reached_goal", "stalled")  # the check episode ends within its budget


class _NanForce(ApfController):
    name = "test_nan_force"

    def act(self, obs):
        cmd, trace = super().act(obs)
        if obs.step == 50:
            cmd.force = np.array([np.nan, 0.0])
        return cmd, trace


class _LeakyState(EbapfController):
    """Keeps a count across episodes in the class: a reset episode is not a fresh one."""

    name = "test_leaky_state"
    episodes = 0

    def reset(self, *, rng, task):
        super().reset(rng=rng, task=task)
        type(self).episodes += 1
        self.rng = np.random.default_rng(type(self).episodes)


class _WrongCounters(ApfController):
    name = "test_wrong_counters"

    def counters(self):
        return {"equilibria": self.equilibria + 1, "sources_injected": 0}


class _Misnamed(ApfController):
    name = "apf"


@pytest.mark.parametrize(("cls", "match"), [
    (_NanForce, r"'test_nan_force': act\(\) at step 50: force .* not a finite"),
    (_LeakyState, r"'test_leaky_state': determinism: a second fresh run with seed 0 differs: trajectory: "),
    (_WrongCounters, r"counters\(\)\['equilibria'\]: 2 but the episode logged 1 equilibrium events"),
    (_Misnamed, r"'test_misnamed': class: name attribute is 'apf'"),
])
def test_check_controller_catches_a_broken_contract(cls, match):
    name = cls.name if cls is not _Misnamed else "test_misnamed"
    register(name, cls)
    try:
        with pytest.raises(ControllerCheckError, match=match):
            check_controller(name)
    finally:
        _registry._REGISTRY.pop(name, None)


_CHILD = textwrap.dedent("""
    import json, sys
    from ebapf_sim.controllers import controller_names
    from ebapf_sim.testing import rollout

    out = {}
    for name in controller_names():
        r = rollout(name, seed=7)
        out[name] = {"trajectory": [[x.hex(), y.hex()] for x, y in r.trajectory.tolist()],
                     "forces": [[x.hex(), y.hex()] for x, y in r.forces.tolist()],
                     "events": list(r.events), "result": r.result}
    json.dump(out, sys.stdout)
""")


@pytest.mark.slow
def test_a_spawned_interpreter_with_another_hash_seed_gives_the_same_runs():
    """Nothing may depend on str hashing or on state a forked worker would inherit."""
    here = os.environ.get("PYTHONHASHSEED", "random")
    env = {**os.environ, "PYTHONHASHSEED": "4242" if here != "4242" else "17"}
    proc = subprocess.run([sys.executable, "-c", _CHILD], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    child = json.loads(proc.stdout)
    assert sorted(child) == sorted(controller_names())
    for name in controller_names():
        mine = rollout(name, seed=7)
        theirs = child[name]
        assert theirs["trajectory"] == [[x.hex(), y.hex()] for x, y in mine.trajectory.tolist()], name
        assert theirs["forces"] == [[x.hex(), y.hex()] for x, y in mine.forces.tolist()], name
        assert theirs["events"] == json.loads(json.dumps(list(mine.events))), name
        assert theirs["result"] == json.loads(json.dumps(mine.result)), name
