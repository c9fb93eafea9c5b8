"""agridem: a discrete element virtual laboratory for agricultural granular materials."""
from agridem._version import __version__

__all__ = ["__version__"]
