"""Controllers: each turns an Observation into a force Command. None imports pymunk or rerun."""

from ebapf_sim.controllers.apf import ApfController, ApfParams
from ebapf_sim.controllers.ebapf import EbapfController, EbapfParams
from ebapf_sim.controllers.registry import (
    ParamError,
    controller_class,
    controller_names,
    make_controller,
    make_params,
    register,
)

__all__ = ["ApfController", "ApfParams", "EbapfController", "EbapfParams", "ParamError", "controller_class",
           "controller_names", "make_controller", "make_params", "register"]

from ebapf_sim.controllers.ebapf_plus import EbapfMemController, EbapfPlusController  # noqa: E402

register("ebapf_plus", EbapfPlusController)
register("ebapf_mem", EbapfMemController)
