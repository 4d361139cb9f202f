# The signature of the dispatch that constrained_control.compiled generates over the surface
# registry and appends to fused.py's text (there is no runtime module of this name).
import numpy as np

def surface_rows(
    kind: int,
    prm: np.ndarray,
    p: np.ndarray,
    pdot: np.ndarray,
    h: np.ndarray,
    N: np.ndarray,
    H: np.ndarray,
) -> bool: ...
