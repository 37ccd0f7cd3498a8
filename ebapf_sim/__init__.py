"""ebapf_sim: APF navigation and the equilibrium-breaking APF (EB-APF) in pymunk worlds."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ebapf_sim")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.1.0"
