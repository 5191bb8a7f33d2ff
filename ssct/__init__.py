"""ssct: screen-space reflection methods (SSLR, HZCT, SSCT, SSSR) as Dr.Jit kernels.

Depends on drjit and numpy only, never on mitsuba or on ``harness``.
"""

from .frame import Camera, Frame, FrameError, Reflection
from .methods import METHODS, HZCTSettings, Method, SSCTSettings, SSLRSettings, SSSRSettings, get_method

__all__ = [
    "Camera",
    "Frame",
    "FrameError",
    "Reflection",
    "METHODS",
    "Method",
    "get_method",
    "SSLRSettings",
    "HZCTSettings",
    "SSCTSettings",
    "SSSRSettings",
]
