"""topomap: topological semantic maps from robot image sequences.

The pipeline (Balaska et al., see ``README.md``) runs one way::

    io -> features -> vocabulary / signatures -> similarity -> communities
       -> temporal -> merge -> mapping (TopoMap) -> localize / viz
"""

from topomap.errors import InputError, MapFileError, TopomapError

__version__ = "0.1.0"

__all__ = ["InputError", "MapFileError", "TopomapError", "__version__"]
