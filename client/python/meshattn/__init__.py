"""meshattn: a client of meshattn-server (learning on triangle meshes with intrinsic,
triangulation-agnostic attention). See meshattn.client for the API."""
from meshattn import errors
from meshattn.client import MESH_ID_HEADER, Client, Mesh, Result
from meshattn.errors import MeshAttnError

__all__ = ["Client", "Mesh", "Result", "MeshAttnError", "errors", "MESH_ID_HEADER"]
__version__ = "0.2.0"
