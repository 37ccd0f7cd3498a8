"""``ebapf_plus``: EB-APF on a navigation function of the known map (see :mod:`.controller`)."""

from ebapf_sim.controllers.ebapf_plus.controller import EbapfPlusController
from ebapf_sim.controllers.ebapf_plus.params import EbapfPlusParams

__all__ = ["EbapfPlusController", "EbapfPlusParams"]
