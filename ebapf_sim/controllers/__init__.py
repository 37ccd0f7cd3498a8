"""Controllers: each turns an Observation into a force Command. None imports pymunk or rerun.

Each controller module registers its classes where they are defined (``@register("name")``);
importing this package imports them all, in the order :func:`controller_names` lists them.
"""

from ebapf_sim.controllers.apf import ApfController, ApfParams
from ebapf_sim.controllers.ebapf import EbapfController, EbapfParams

# isort: split
# the baselines after the paper's two controllers: registration order is import order
from ebapf_sim.controllers.baselines import RandomWalkController, VirtualTargetController
from ebapf_sim.controllers.registry import (
    PARAM_ALIASES,
    ParamError,
    controller_class,
    controller_names,
    make_controller,
    make_params,
    param_names,
    register,
)

__all__ = ["PARAM_ALIASES", "ApfController", "ApfParams", "EbapfController", "EbapfParams", "ParamError",
           "RandomWalkController", "VirtualTargetController", "controller_class", "controller_names", "make_controller",
           "make_params", "param_names", "register"]

from ebapf_sim.controllers.ebapf_plus import EbapfPlusController  # noqa: E402

register("ebapf_plus", EbapfPlusController)
