"""vigil: GPU (wgpu) perception pipelines — sonar CML and stereo VISTA — from Python.

Every function runs the code the ``vigil`` command line runs, so its results are the CLI's
bytes; keyword arguments are the CLI's flags with underscores (``p_d=0.9`` is ``--p-d 0.9``)
and are parsed by the CLI's own parser, so a bad value gets the CLI's message.

- One execution context, :class:`Gpu`, holds the device (or the CPU reference kernels),
  its pipelines and buffers. Calls that are not given ``gpu=`` share one, opened on first
  use (:func:`default_gpu`). ``VIGIL_FORCE_CPU=1`` and ``VIGIL_ADAPTER=<name>`` are
  honoured when it opens.
- The GIL is released while vigil works, so threads can overlap calls on different
  contexts.
- Errors: ``ValueError`` for bad input or parameters, ``RuntimeError`` for device
  failures; the message is the CLI's ``vigil: error: ...`` line without its prefix.

>>> import numpy as np, vigil
>>> vigil.info()["backend"] in ("gpu", "cpu")
True
"""

from os import PathLike
from typing import Any, Dict, Optional, Sequence, Union

import numpy as np

from . import _vigil
from ._vigil import Cml, Gpu, __version__, default_gpu

__all__ = [
    "Cml",
    "Gpu",
    "__version__",
    "cml_run",
    "default_gpu",
    "fovea",
    "info",
    "median",
    "segment_run",
    "sonar_segment",
    "stereo_disparity",
    "vista_run",
]

Level = Union[str, int]
PathType = Union[str, "PathLike[str]"]


def info() -> Dict[str, Any]:
    """Adapter, backend, driver and limits of the default context (as ``vigil info``).

    Keys: ``version``, ``backend`` ("gpu" or "cpu"), ``adapter``; on a GPU also ``api``,
    ``device_type``, ``driver``, ``driver_info`` and the ``max_*`` limits; on the CPU
    reference ``reason`` says why.

    >>> import vigil
    >>> sorted(k for k in vigil.info() if k in ("adapter", "backend", "version"))
    ['adapter', 'backend', 'version']
    """
    return _vigil.info()


def median(img: np.ndarray, k: int = 5, *, gpu: Optional[Gpu] = None) -> np.ndarray:
    """Median filter of the sonar front end: ``uint8[H, W]`` in, ``uint8[H, W]`` out.

    ``k`` is the odd window side (1 = off, 3..15); the border is handled as the front end
    does it (``vigil sonar segment --median k``).

    >>> import numpy as np, vigil
    >>> img = np.zeros((32, 32), np.uint8); img[10, 10] = 255   # one speckle
    >>> int(vigil.median(img, k=3).max())
    0
    """
    return _vigil.median(img, k, gpu=gpu)


def sonar_segment(
    img: np.ndarray,
    median: int = 5,
    low: Level = "97%",
    high: Level = "99%",
    min_area: int = 1,
    *,
    out: Optional[PathType] = None,
    name: str = "frame",
    gpu: Optional[Gpu] = None,
    **flags: Any,
) -> Dict[str, np.ndarray]:
    """Blobs of ``vigil sonar segment`` on a bare image (pixel units), as numpy columns.

    The dict's keys are the blob CSV's columns in order (``id, x_m, y_m, ..., root,
    truncated``), one array each. ``low``/``high`` are percentiles ("97%") or gray values
    (200). Other CLI flags: ``detection="range"``, ``keep_border=True``. With ``out=DIR``
    it also writes ``DIR/<name>.csv`` and ``DIR/<name>_overlay.png`` exactly as the CLI.

    >>> import numpy as np, vigil
    >>> img = np.full((64, 64), 10, np.uint8); img[20:30, 30:40] = 250
    >>> b = vigil.sonar_segment(img, low=100, high=200)
    >>> int(b["area_px"][0]), list(b)[:3]      # the 5x5 median rounds each corner
    (88, ['id', 'x_m', 'y_m'])
    """
    return _vigil.sonar_segment(
        img, median, low, high, min_area, out=out, name=name, gpu=gpu, **flags
    )


def stereo_disparity(
    left: np.ndarray,
    right: np.ndarray,
    max_disp: int = 64,
    block: int = 9,
    lr_tol: int = 1,
    uniqueness: int = 15,
    subpixel: bool = True,
    *,
    gpu: Optional[Gpu] = None,
    **flags: Any,
) -> np.ndarray:
    """SAD disparity of a rectified pair, as ``vigil stereo disparity`` computes it.

    ``left``/``right``: ``uint8[H, W]``. Returns ``float32[H, W]`` in pixels, ``inf`` where
    the match was rejected. ``lr_tol=-1`` disables the left/right check; other CLI flags:
    ``min_disp``, ``sad_max``, ``texture``, ``prefilter_cap``.

    >>> import numpy as np, vigil
    >>> rng = np.random.default_rng(1)
    >>> right = rng.integers(0, 256, (48, 96), dtype=np.uint8)
    >>> left = np.roll(right, 7, axis=1)             # the scene 7 px to the right
    >>> d = vigil.stereo_disparity(left, right, max_disp=16, block=5)
    >>> float(np.median(d[:, 30:80][np.isfinite(d[:, 30:80])]))
    7.0
    """
    return _vigil.stereo_disparity(
        left, right, max_disp, block, lr_tol, uniqueness, subpixel, gpu=gpu, **flags
    )


def fovea(
    img: np.ndarray,
    disp: Optional[np.ndarray] = None,
    rings: int = 64,
    wedges: int = 128,
    *,
    gpu: Optional[Gpu] = None,
    **flags: Any,
) -> Dict[str, Any]:
    """Log-polar fovea of ``vigil stereo segment`` (centred on the image).

    ``img``: ``uint8[H, W]``; ``disp``: ``float32[H, W]`` (inf/NaN/negative = invalid) or
    None. Returns ``intensity`` and ``disparity`` (``float32[rings, wedges]``, NaN = no
    valid disparity), ``counts`` and ``valid`` (pixels per sector), and the images the CLI
    writes: ``intensity_image``/``disparity_image`` (``uint8[H, W]``, fovea_intensity.png /
    fovea_disparity.png) and ``cortical`` (``uint8[rings, wedges]``, cortical.png). Other
    CLI flags: ``fovea`` (disc radius, px), ``max_radius``, ``stat="mean"``.

    >>> import numpy as np, vigil
    >>> f = vigil.fovea(np.full((120, 160), 77, np.uint8), rings=16, wedges=32)
    >>> f["intensity"].shape, float(f["intensity"].max())
    ((16, 32), 77.0)
    """
    return _vigil.fovea(img, disp, rings, wedges, gpu=gpu, **flags)


def cml_run(
    seq_dir: Optional[PathType], out_dir: PathType, *, gpu: Optional[Gpu] = None, **config: Any
) -> Dict[str, Any]:
    """``vigil cml run SEQ --out OUT`` with ``config`` as flags; returns the summary.

    ``seq_dir=None`` with ``observations=``, ``odometry=`` (and ``truth=``) runs a landmark
    log, as ``vigil cml run --observations ...`` without a sequence folder.

    The summary is the ``--json`` object (``frames``, ``targets``, ``health``, ...). The
    outputs (map.json, trajectory.csv, plots, ...) are the CLI's bytes. A run that the CLI
    ends with an error (e.g. skipped frames) raises, with the summary as ``e.summary``.

    >>> import vigil
    >>> s = vigil.cml_run("assets/sonar/sim_tank", "/tmp/vigil-doc-cml", associator="gnn")  # doctest: +SKIP
    >>> s["frames"], s["health"]  # doctest: +SKIP
    (17, 'ok')
    """
    return _vigil.cml_run(seq_dir, out_dir, gpu=gpu, **config)


def vista_run(
    seq_dir: PathType, out_dir: PathType, *, gpu: Optional[Gpu] = None, **config: Any
) -> Dict[str, Any]:
    """``vigil vista run SEQ --out OUT`` with ``config`` as flags; returns the summary.

    >>> import vigil
    >>> s = vigil.vista_run("assets/vista/flight_sign", "/tmp/vigil-doc-vista", panel_every=0)  # doctest: +SKIP
    >>> s["frames"]  # doctest: +SKIP
    5
    """
    return _vigil.vista_run(seq_dir, out_dir, gpu=gpu, **config)


def segment_run(
    inputs: Union[PathType, Sequence[PathType]],
    out_dir: PathType,
    *,
    gpu: Optional[Gpu] = None,
    **flags: Any,
) -> Dict[str, Any]:
    """``vigil sonar segment INPUTS... --out OUT`` with ``flags``; returns the summary.

    >>> import vigil
    >>> s = vigil.segment_run("assets/sonar/b002_crop.toml", "/tmp/vigil-doc-seg", median=7)  # doctest: +SKIP
    >>> s["ok"]  # doctest: +SKIP
    1
    """
    return _vigil.segment_run(inputs, out_dir, gpu=gpu, **flags)
