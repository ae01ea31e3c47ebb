"""Type stubs of the vigil package (the functions are documented in vigil/__init__.py)."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

Level = Union[str, int]
PathType = Union[str, PathLike[str]]

class Gpu:
    """One execution context (GPU device or CPU reference kernels), reused across calls."""

    def __init__(self) -> None: ...
    @property
    def backend(self) -> str: ...
    def info(self) -> Dict[str, Any]: ...

class Cml:
    """Streaming CML over sonar frames that share one frame geometry."""

    def __init__(self, config: Optional[Dict[str, Any]] = None, *, gpu: Optional[Gpu] = None) -> None: ...
    def step(
        self,
        frame: npt.NDArray[np.uint8],
        time: float,
        odometry: Optional[Sequence[float]] = None,
    ) -> Dict[str, Any]: ...
    def map(self) -> Optional[Dict[str, Any]]: ...
    def finish(self, out_dir: Optional[PathType] = None) -> Dict[str, Any]: ...
    def __len__(self) -> int: ...

def default_gpu() -> Gpu: ...
def info() -> Dict[str, Any]: ...
def median(img: npt.NDArray[np.uint8], k: int = 5, *, gpu: Optional[Gpu] = None) -> npt.NDArray[np.uint8]: ...
def sonar_segment(
    img: npt.NDArray[np.uint8],
    median: int = 5,
    low: Level = "97%",
    high: Level = "99%",
    min_area: int = 1,
    *,
    out: Optional[PathType] = None,
    name: str = "frame",
    gpu: Optional[Gpu] = None,
    **flags: Any,
) -> Dict[str, npt.NDArray[Any]]: ...
def stereo_disparity(
    left: npt.NDArray[np.uint8],
    right: npt.NDArray[np.uint8],
    max_disp: int = 64,
    block: int = 9,
    lr_tol: int = 1,
    uniqueness: int = 15,
    subpixel: bool = True,
    *,
    gpu: Optional[Gpu] = None,
    **flags: Any,
) -> npt.NDArray[np.float32]: ...
def fovea(
    img: npt.NDArray[np.uint8],
    disp: Optional[npt.NDArray[np.float32]] = None,
    rings: int = 64,
    wedges: int = 128,
    *,
    gpu: Optional[Gpu] = None,
    **flags: Any,
) -> Dict[str, Any]: ...
def cml_run(seq_dir: Optional[PathType], out_dir: PathType, *, gpu: Optional[Gpu] = None, **config: Any) -> Dict[str, Any]: ...
def vista_run(seq_dir: PathType, out_dir: PathType, *, gpu: Optional[Gpu] = None, **config: Any) -> Dict[str, Any]: ...
def segment_run(
    inputs: Union[PathType, Sequence[PathType]],
    out_dir: PathType,
    *,
    gpu: Optional[Gpu] = None,
    **flags: Any,
) -> Dict[str, Any]: ...
