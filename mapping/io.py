"""ROS map_server I/O: PGM/PNG images with their YAML, read and written.

Reading follows map_server's ``loadMapFromFile``: the mean of the colour
channels, optional negation, then ``occ = (255 - value) / 255`` against
``occupied_thresh``/``free_thresh`` in ``trinary``, ``scale`` or ``raw`` mode.
Images store the top row first, grids the bottom row first (ROS), so every
read and write flips rows. Writes are atomic (temporary file, then rename).
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from mapping.errors import MapFormatError, MapValueError, OutputError
from mapping.grid import (
    DEFAULT_MAX_CELLS,
    FREE_THRESH,
    OCCUPIED_THRESH,
    OccupancyGrid,
    Pose2,
    check_cell_limit,
    logit,
)
from mapping.preprocess import normalize_shades

MODES = ("trinary", "scale", "raw")
#: The grey map_saver writes for unknown cells.
UNKNOWN_PIXEL = 205
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_UMASK = os.umask(0)
os.umask(_UMASK)


class MapWarning(UserWarning):
    """A recoverable oddity in a map file (a relocated image, a remapped shade)."""


@dataclass(frozen=True)
class MapMeta:
    """The map_server YAML fields, validated."""

    image: Path
    resolution_m: float
    origin: Pose2
    negate: bool = False
    occupied_thresh: float = OCCUPIED_THRESH
    free_thresh: float = FREE_THRESH
    mode: str = "trinary"


# -- atomic writes -------------------------------------------------------------------
def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    A reader never sees a half-written file, and a failure leaves any old file intact.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600; a result file should read like any other
    except OSError as exc:
        raise OutputError(f"cannot write here: {exc.strerror or exc}", path=path) from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(f"cannot write: {exc.strerror or exc}", path=path) from exc
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_writable_dir(path: str | Path) -> Path:
    """Create ``path`` if needed and prove it is writable, before any long work starts."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise OutputError(f"output folder is not writable: {exc.strerror or exc}", path=path) from exc
    return path


# -- images --------------------------------------------------------------------------
def _pgm_header(data: bytes, path: Path) -> tuple[str, int, int, int, int, list[str]]:
    """Parse a binary/ASCII PGM header: magic, width, height, maxval, data offset, comments."""
    tokens: list[str] = []
    comments: list[str] = []
    i, n = 0, len(data)
    while len(tokens) < 4:
        while i < n and data[i : i + 1].isspace():
            i += 1
        if i >= n:
            raise MapFormatError("truncated PGM header", path=path)
        if data[i : i + 1] == b"#":
            j = data.find(b"\n", i)
            j = n if j < 0 else j
            comments.append(data[i + 1 : j].decode("latin-1").strip())
            i = j
            continue
        j = i
        while j < n and not data[j : j + 1].isspace() and data[j : j + 1] != b"#":
            j += 1
        tokens.append(data[i:j].decode("latin-1"))
        i = j
    if i >= n and tokens[0] == "P5":
        raise MapFormatError("truncated PGM: no pixel data after the header", path=path)
    magic = tokens[0]
    try:
        width, height, maxval = (int(t) for t in tokens[1:4])
    except ValueError:
        raise MapFormatError(f"bad PGM header values {tokens[1:4]!r}", path=path) from None
    if width < 1 or height < 1 or not 1 <= maxval <= 65535:
        raise MapFormatError(f"bad PGM size {width}x{height} or maxval {maxval}", path=path)
    return magic, width, height, maxval, i + 1, comments


def read_image(
    path: str | Path, *, max_cells: int = DEFAULT_MAX_CELLS
) -> tuple[np.ndarray, np.ndarray | None, list[str]]:
    """Read a PGM (P5/P2, 8/16-bit) or PNG into grey levels on a 0..255 float scale.

    Returns ``(grey, alpha, comments)`` with the image's top row first, as stored.
    Colour is averaged over channels as map_server does; ``alpha`` is None
    without an alpha channel.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MapFormatError("image file not found", path=path) from None
    except OSError as exc:
        raise MapFormatError(f"cannot read image: {exc.strerror or exc}", path=path) from exc
    if data[:2] in (b"P5", b"P2"):
        magic, w, h, maxval, off, comments = _pgm_header(data, path)
        check_cell_limit((h, w), max_cells, path=path)
        if magic == "P5":
            dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
            need = w * h * dtype.itemsize
            if len(data) - off < need:
                raise MapFormatError(
                    f"truncated PGM: {len(data) - off} bytes of pixel data, expected {need} for {w}x{h}",
                    path=path,
                )
            pix = np.frombuffer(data, dtype, count=w * h, offset=off).reshape(h, w)
        else:
            try:
                pix = np.array(data[off - 1 :].split()[: w * h], dtype=np.int64)
            except ValueError:
                raise MapFormatError("bad ASCII PGM pixel data", path=path) from None
            if pix.size != w * h:
                raise MapFormatError(f"truncated PGM: {pix.size} of {w * h} pixels", path=path)
            pix = pix.reshape(h, w)
        if pix.max(initial=0) > maxval:
            raise MapFormatError(f"pixel value {int(pix.max())} exceeds maxval {maxval}", path=path)
        return pix.astype(np.float64) * (255.0 / maxval), None, comments
    if data[:8] == _PNG_MAGIC:
        if len(data) >= 24:
            w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
            check_cell_limit((h, w), max_cells, path=path)
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.size == 0:
            raise MapFormatError("corrupt or truncated PNG", path=path)
        scale = 255.0 / 65535.0 if img.dtype == np.uint16 else 1.0
        img = img.astype(np.float64) * scale
        if img.ndim == 2:
            return img, None, []
        channels = img.shape[2]
        if channels in (2, 4):
            return img[..., : channels - 1].mean(axis=2), img[..., -1], []
        return img.mean(axis=2), None, []
    raise MapFormatError(f"not a PGM or PNG image (starts with {data[:8]!r})", path=path)


def pixels_to_prob(
    grey: np.ndarray,
    alpha: np.ndarray | None,
    *,
    mode: str = "trinary",
    negate: bool = False,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
    unknown_mask: np.ndarray | None = None,
) -> np.ndarray:
    """map_server's pixel -> occupancy rule, as probabilities with 0.5 for unknown.

    ``trinary``: 1 / 0 / 0.5. ``scale``: the pixel's own occupancy ``occ`` between
    the thresholds (map_server's 1..99), except the unknown grey 205 and
    transparent pixels, which stay unknown. Pixels in ``unknown_mask`` are
    unknown in every mode. ``raw``: the value is the ROS
    percentage, and values above 100 are unknown.
    """
    if mode not in MODES:
        raise MapValueError(f"mode must be one of {MODES}, got {mode!r}")
    value = 255.0 - grey if negate else grey
    if mode == "raw":
        prob = np.where(value <= 100, value / 100.0, 0.5)
    else:
        occ = (255.0 - value) / 255.0
        between = np.ones(value.shape, bool) if mode == "trinary" else np.rint(value) == UNKNOWN_PIXEL
        if alpha is not None:
            between |= alpha < 1.0
        prob = np.where(between, 0.5, occ)
        prob[occ > occupied_thresh] = 1.0
        prob[occ < free_thresh] = 0.0
    if unknown_mask is not None:
        prob[unknown_mask] = 0.5
    return prob


# -- YAML ----------------------------------------------------------------------------
def _number(doc: dict, key: str, path: Path, default=None) -> float:
    if key not in doc:
        if default is None:
            raise MapFormatError(f"YAML has no {key!r} field", path=path)
        return default
    v = doc[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MapFormatError(f"YAML field {key!r} must be a finite number, got {v!r}", path=path)
    return float(v)


def read_meta(yaml_path: str | Path) -> MapMeta:
    """Parse and validate a map_server YAML; resolve its image path.

    An absolute ``image`` path that does not exist (the author's machine) falls
    back to the file of the same name beside the YAML, with a warning.
    """
    path = Path(yaml_path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MapFormatError("map YAML not found", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFormatError(f"cannot read map YAML: {exc}", path=path) from exc
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "parse error"
        raise MapFormatError(f"invalid YAML: {first}", path=path) from None
    if not isinstance(doc, dict):
        raise MapFormatError(f"map YAML must be a mapping, got {type(doc).__name__}", path=path)
    image = doc.get("image")
    if not isinstance(image, str) or not image.strip():
        raise MapFormatError(f"YAML field 'image' must be a file name, got {image!r}", path=path)
    resolution = _number(doc, "resolution", path)
    if resolution <= 0:
        raise MapFormatError(f"resolution must be > 0, got {resolution!r}", path=path)
    origin = doc.get("origin")
    if (
        not isinstance(origin, (list, tuple))
        or len(origin) != 3
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in origin)
        or not all(math.isfinite(v) for v in origin)
    ):
        raise MapFormatError(f"origin must be [x, y, yaw] numbers, got {origin!r}", path=path)
    negate = doc.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapFormatError(f"negate must be 0 or 1, got {negate!r}", path=path)
    occ = _number(doc, "occupied_thresh", path, OCCUPIED_THRESH)
    free = _number(doc, "free_thresh", path, FREE_THRESH)
    if not 0.0 <= free < occ <= 1.0:
        raise MapFormatError(
            f"need 0 <= free_thresh < occupied_thresh <= 1, got free_thresh={free}, occupied_thresh={occ}",
            path=path,
        )
    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise MapFormatError(f"mode must be one of {MODES}, got {mode!r}", path=path)
    img = Path(image)
    if not img.is_absolute():
        img = path.parent / img
    elif not img.exists() and (path.parent / img.name).exists():
        warnings.warn(
            f"{path}: image {str(image)!r} does not exist; using {img.name!r} beside the YAML",
            MapWarning,
            stacklevel=2,
        )
        img = path.parent / img.name
    return MapMeta(img, resolution, Pose2(*map(float, origin)), bool(negate), occ, free, mode)


_RES_COMMENT = re.compile(r"([0-9]*\.?[0-9]+)\s*m/pix")


def read_map(
    yaml_path: str | Path,
    *,
    max_cells: int = DEFAULT_MAX_CELLS,
    normalize: bool = True,
) -> OccupancyGrid:
    """Load a ROS map (YAML + image) as an :class:`OccupancyGrid`.

    ``normalize`` applies the seed's unknown-shade normalisation
    (:func:`mapping.preprocess.normalize_shades`); it leaves map_saver output unchanged.
    """
    meta = read_meta(yaml_path)
    grey, alpha, comments = read_image(meta.image, max_cells=max_cells)
    for c in comments:
        m = _RES_COMMENT.search(c)
        if m and not math.isclose(float(m.group(1)), meta.resolution_m, rel_tol=1e-3):
            raise MapFormatError(
                f"image/YAML mismatch: image says {m.group(1)} m/pix, YAML says "
                f"resolution {meta.resolution_m}",
                path=meta.image,
            )
    return _to_grid(grey, alpha, meta, normalize=normalize, source=meta.image)


def read_image_map(
    image_path: str | Path,
    resolution_m: float,
    *,
    origin: Pose2 = Pose2(0.0, 0.0, 0.0),
    mode: str = "trinary",
    negate: bool = False,
    max_cells: int = DEFAULT_MAX_CELLS,
    normalize: bool = True,
) -> OccupancyGrid:
    """Load a bare PGM/PNG with no YAML, given its resolution (ROS default thresholds)."""
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise MapValueError(f"resolution must be > 0, got {resolution_m!r}", path=image_path)
    meta = MapMeta(Path(image_path), float(resolution_m), Pose2(*origin), negate, mode=mode)
    grey, alpha, _ = read_image(meta.image, max_cells=max_cells)
    return _to_grid(grey, alpha, meta, normalize=normalize, source=meta.image)


def _to_grid(grey, alpha, meta: MapMeta, *, normalize: bool, source: Path) -> OccupancyGrid:
    unknown_mask = None
    if normalize and meta.mode != "raw":
        value = 255.0 - grey if meta.negate else grey
        fixed, unknown_mask, report = normalize_shades(
            value, occupied_thresh=meta.occupied_thresh, free_thresh=meta.free_thresh
        )
        if report.changed:
            warnings.warn(f"{source}: {report.describe()}", MapWarning, stacklevel=3)
            grey = 255.0 - fixed if meta.negate else fixed
    prob = pixels_to_prob(
        grey,
        alpha,
        mode=meta.mode,
        negate=meta.negate,
        occupied_thresh=meta.occupied_thresh,
        free_thresh=meta.free_thresh,
        unknown_mask=unknown_mask,
    )
    return OccupancyGrid(logit(prob[::-1]), meta.resolution_m, meta.origin)


def load_map(
    path: str | Path,
    *,
    resolution_m: float | None = None,
    max_cells: int = DEFAULT_MAX_CELLS,
) -> OccupancyGrid:
    """Load ``path``: a YAML, or an image given ``resolution_m`` (the CLI's entry point)."""
    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        return read_map(path, max_cells=max_cells)
    if resolution_m is None:
        raise MapFormatError("an image without a YAML needs --resolution", path=path)
    return read_image_map(path, resolution_m, max_cells=max_cells)


# -- writing -------------------------------------------------------------------------
def grid_to_pixels(grid: OccupancyGrid, mode: str = "trinary") -> np.ndarray:
    """8-bit image (top row first) in map_saver's conventions.

    ``trinary``: occupied 0, free 254, unknown 205. ``scale``: ``255 * (1 - p)``
    for observed cells (205 is reserved for unknown), unknown 205.
    """
    if mode == "trinary":
        img = np.full(grid.shape, UNKNOWN_PIXEL, np.uint8)
        img[grid.free] = 254
        img[grid.occupied] = 0
    elif mode == "scale":
        px = np.rint(255.0 * (1.0 - grid.prob.astype(np.float64))).astype(np.int64)
        px[px == UNKNOWN_PIXEL] = UNKNOWN_PIXEL + 1
        px[grid.logodds == 0] = UNKNOWN_PIXEL
        img = px.astype(np.uint8)
    else:
        raise MapValueError(f"write mode must be 'trinary' or 'scale', got {mode!r}")
    return np.ascontiguousarray(img[::-1])


def encode_pgm(pixels: np.ndarray, comment: str = "") -> bytes:
    h, w = pixels.shape
    head = f"P5\n# {comment}\n{w} {h}\n255\n" if comment else f"P5\n{w} {h}\n255\n"
    return head.encode("ascii") + np.ascontiguousarray(pixels, np.uint8).tobytes()


def write_map(grid: OccupancyGrid, yaml_path: str | Path, *, mode: str = "trinary") -> Path:
    """Write ``grid`` as ``<stem>.pgm`` + ``yaml_path`` (map_saver format), atomically.

    Returns the image path. The image goes first, so a YAML never points at a
    missing or partial image.
    """
    yaml_path = Path(yaml_path)
    if yaml_path.suffix.lower() not in (".yaml", ".yml"):
        raise OutputError("map output must end in .yaml", path=yaml_path)
    pgm_path = yaml_path.with_suffix(".pgm")
    pixels = grid_to_pixels(grid, mode)
    atomic_write_bytes(pgm_path, encode_pgm(pixels, f"CREATOR: gridmerge {grid.resolution_m:.3f} m/pix"))
    meta = {
        "image": pgm_path.name,
        "mode": mode,
        "resolution": float(grid.resolution_m),
        "origin": [float(v) for v in grid.origin],
        "negate": 0,
        "occupied_thresh": OCCUPIED_THRESH,
        "free_thresh": FREE_THRESH,
    }
    atomic_write_bytes(yaml_path, yaml.safe_dump(meta, sort_keys=False).encode("utf-8"))
    return pgm_path
