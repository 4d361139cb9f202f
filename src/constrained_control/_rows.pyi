# The signatures of the dispatches that constrained_control.compiled generates over the surface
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
def frame_rows(
    kind: int,
    prm: np.ndarray,
    p: np.ndarray,
    R: np.ndarray,
    pdot: np.ndarray,
    omega: np.ndarray,
    h: np.ndarray,
    N: np.ndarray,
    W: np.ndarray,
    H: np.ndarray,
    Hw: np.ndarray,
) -> bool: ...
def surface_third(
    kind: int,
    prm: np.ndarray,
    p: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    T: np.ndarray,
    pp: np.ndarray,
    pm: np.ndarray,
    hs: np.ndarray,
    Ns: np.ndarray,
    Hp: np.ndarray,
    Hm: np.ndarray,
) -> bool: ...
