"""The stereo images kept beside a dataset: one compressed image stream per camera, by sample id.

A dataset folder with images has ``images/store.json`` (codec, quality, eyes) and one stream file
per eye (``images/left.stream``, ``images/right.stream``). A stream is a sequence of records:
``b"CLIM"``, sample id (int64 LE), payload length (uint32 LE), the encoded image (PNG, WebP or
JPEG bytes as OpenCV writes them), CRC-32 of the payload (uint32 LE). Records are appended in
sample-id order, each stream flushed and synced before the sample's CSV row is written, so a row
always has its images.

Crash safety: on resume a torn or corrupt tail record is cut, and so is every record whose sample
id the CSV has not reached (images of the sample in flight when the collection died); the resumed
run then writes that id afresh. Reading scans the record headers once to build the index.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from calibrationless.dataset.format import DatasetError
from calibrationless.files import write_atomic

IMAGES_DIR = "images"
STORE_FILE = "store.json"
STREAM_SUFFIX = ".stream"
EYES: tuple[str, ...] = ("left", "right")
_MAGIC = b"CLIM"
_HEAD = struct.Struct("<4sqI")
_CRC = struct.Struct("<I")
STORE_VERSION = 1
# codec -> (file extension OpenCV encodes to, quality parameter or None, lossless)
CODECS: dict[str, tuple[str, int | None, bool]] = {
    "jpeg-roi": (".jpg", cv2.IMWRITE_JPEG_QUALITY, False),
    "jpeg": (".jpg", cv2.IMWRITE_JPEG_QUALITY, False),
    "webp": (".webp", cv2.IMWRITE_WEBP_QUALITY, False),
    "png": (".png", cv2.IMWRITE_PNG_COMPRESSION, True),
    "webp-lossless": (".webp", cv2.IMWRITE_WEBP_QUALITY, True),
}
# Sensor noise makes whole images incompressible without loss (about 480 kB a 640x480 frame), and
# lossy coding moves the colour threshold's crossings at the object's edges by a pixel or two. So
# the default keeps the frame as JPEG and, losslessly (PNG), the region around the detected object,
# pasted back on decoding: a detector re-run there sees the very pixels the collection saw.
DEFAULT_CODEC = "jpeg-roi"
DEFAULT_QUALITY = 40
ROI_MARGIN_PX = 4  # beyond the detector's 3x3 opening and closing (the blob's pixels and 1 px around decide it)
_ROI_HEAD = struct.Struct("<4sIH")
_ROI_REC = struct.Struct("<HHI")
_ROI_MAGIC = b"JROI"


@dataclass(frozen=True)
class ImageCodec:
    """How images are compressed: ``name`` one of :data:`CODECS`; ``quality`` 1..100 for the lossy
    codecs (ignored by the lossless ones)."""

    name: str = DEFAULT_CODEC
    quality: int = DEFAULT_QUALITY

    def __post_init__(self) -> None:
        if self.name not in CODECS:
            raise DatasetError(f"image codec '{self.name}' unknown ({', '.join(CODECS)})")
        if not (isinstance(self.quality, int) and 1 <= self.quality <= 100):
            raise DatasetError(f"image codec quality must be an integer 1..100 (got {self.quality!r})")

    @property
    def lossless(self) -> bool:
        return CODECS[self.name][2]

    def _params(self) -> list[int]:
        _, key, _ = CODECS[self.name]
        if self.name == "png":
            return [int(key), 3]  # zlib level 3: near the smallest files at a fraction of level 9's time
        if self.name == "webp-lossless":
            return [int(key), 101]  # OpenCV: WebP quality above 100 selects lossless
        return [int(key), int(self.quality)]

    def _encode(self, image_bgr: np.ndarray, ext: str, params: list[int]) -> bytes:
        ok, buf = cv2.imencode(ext, image_bgr, params)
        if not ok:
            raise DatasetError(f"image codec '{self.name}': OpenCV could not encode a {image_bgr.shape} image")
        return buf.tobytes()

    def encode(self, image_bgr: np.ndarray, rois_px: list[tuple[float, float, float, float]] = ()) -> bytes:
        """The encoded image; ``rois_px`` (x, y, w, h boxes, e.g. detections) are kept losslessly by
        ``jpeg-roi`` (with :data:`ROI_MARGIN_PX` around them) and ignored by the other codecs."""
        body = self._encode(image_bgr, CODECS[self.name][0], self._params())
        if self.name != "jpeg-roi":
            return body
        h, w = image_bgr.shape[:2]
        parts = [_ROI_HEAD.pack(_ROI_MAGIC, len(body), 0), body]
        n = 0
        for box in rois_px:
            if not all(np.isfinite(box)):
                continue
            x0 = max(0, int(np.floor(box[0])) - ROI_MARGIN_PX)
            y0 = max(0, int(np.floor(box[1])) - ROI_MARGIN_PX)
            x1 = min(w, int(np.ceil(box[0] + box[2])) + ROI_MARGIN_PX)
            y1 = min(h, int(np.ceil(box[1] + box[3])) + ROI_MARGIN_PX)
            if x1 <= x0 or y1 <= y0:
                continue
            png = self._encode(np.ascontiguousarray(image_bgr[y0:y1, x0:x1]), ".png",
                               [cv2.IMWRITE_PNG_COMPRESSION, 1])
            parts += [_ROI_REC.pack(x0, y0, len(png)), png]
            n += 1
        parts[0] = _ROI_HEAD.pack(_ROI_MAGIC, len(body), n)
        return b"".join(parts)

    @staticmethod
    def _imdecode(data: bytes | memoryview) -> np.ndarray:
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise DatasetError("stored image: OpenCV could not decode it")
        return img

    @staticmethod
    def decode(payload: bytes) -> np.ndarray:
        if payload[:4] != _ROI_MAGIC:
            return ImageCodec._imdecode(payload)
        view = memoryview(payload)
        _, n_body, n_roi = _ROI_HEAD.unpack_from(view, 0)
        at = _ROI_HEAD.size
        img = ImageCodec._imdecode(view[at:at + n_body])
        at += n_body
        for _ in range(n_roi):
            x0, y0, n_png = _ROI_REC.unpack_from(view, at)
            at += _ROI_REC.size
            patch = ImageCodec._imdecode(view[at:at + n_png])
            at += n_png
            img[y0:y0 + patch.shape[0], x0:x0 + patch.shape[1]] = patch
        return img


@dataclass(frozen=True)
class _Record:
    sample_id: int
    offset: int  # of the payload
    length: int


def _scan(path: Path) -> tuple[list[_Record], int]:
    """The whole records of a stream, and the byte offset where the first bad or torn one starts."""
    records: list[_Record] = []
    if not path.is_file():
        return records, 0
    size = path.stat().st_size
    good = 0
    with path.open("rb") as fh:
        while True:
            head = fh.read(_HEAD.size)
            if len(head) < _HEAD.size:
                break
            magic, sid, length = _HEAD.unpack(head)
            if magic != _MAGIC or good + _HEAD.size + length + _CRC.size > size:
                break
            payload = fh.read(length)
            (crc,) = _CRC.unpack(fh.read(_CRC.size))
            if zlib.crc32(payload) != crc:
                break
            records.append(_Record(int(sid), good + _HEAD.size, length))
            good += _HEAD.size + length + _CRC.size
    return records, good


def _truncate(path: Path, size: int) -> None:
    with path.open("r+b") as fh:
        fh.truncate(size)
        fh.flush()
        os.fsync(fh.fileno())


def has_images(folder: str | os.PathLike) -> bool:
    return (Path(folder) / IMAGES_DIR / STORE_FILE).is_file()


def _read_store_json(folder: Path) -> dict:
    path = folder / IMAGES_DIR / STORE_FILE
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing file (the dataset keeps no images)") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(info, dict) or info.get("version") != STORE_VERSION:
        raise DatasetError(f"{path}: image store version {info.get('version') if isinstance(info, dict) else None!r}"
                           f", this toolkit reads {STORE_VERSION}")
    return info


class ImageStoreWriter:
    """Appends each sample's stereo pair to the per-eye streams, crash-safely (see the module)."""

    def __init__(self, folder: Path, codec: ImageCodec, next_sample_id: int) -> None:
        self.folder = folder
        self.codec = codec
        self.next_sample_id = next_sample_id
        self.bytes_written = 0
        d = folder / IMAGES_DIR
        self._fh = {eye: (d / f"{eye}{STREAM_SUFFIX}").open("ab") for eye in EYES}

    @classmethod
    def create(cls, folder: str | os.PathLike, codec: ImageCodec | None = None) -> ImageStoreWriter:
        folder = Path(folder)
        codec = codec or ImageCodec()
        d = folder / IMAGES_DIR
        if any((d / f"{eye}{STREAM_SUFFIX}").exists() for eye in EYES):
            raise DatasetError(f"{d}: already holds images (resume the collection, or use another folder)")
        d.mkdir(parents=True, exist_ok=True)
        info = {"version": STORE_VERSION, "eyes": list(EYES), **asdict(codec)}
        write_atomic(d / STORE_FILE, json.dumps(info, indent=2, sort_keys=True))
        for eye in EYES:
            (d / f"{eye}{STREAM_SUFFIX}").touch()
        return cls(folder, codec, next_sample_id=0)

    @classmethod
    def resume(cls, folder: str | os.PathLike, next_sample_id: int) -> ImageStoreWriter:
        """Reopen the store of a dataset whose CSV's next sample id is ``next_sample_id``: cut torn
        records and the images of samples the CSV does not hold."""
        folder = Path(folder)
        info = _read_store_json(folder)
        codec = ImageCodec(name=str(info.get("name")), quality=int(info.get("quality", DEFAULT_QUALITY)))
        for eye in EYES:
            path = folder / IMAGES_DIR / f"{eye}{STREAM_SUFFIX}"
            if not path.exists():
                path.touch()
            records, good = _scan(path)
            keep = good
            for r in records:
                if r.sample_id >= next_sample_id:
                    keep = r.offset - _HEAD.size
                    break
            if keep != path.stat().st_size:
                _truncate(path, keep)
        return cls(folder, codec, next_sample_id=next_sample_id)

    def append(self, sample_id: int, images_bgr: dict[str, np.ndarray],
               rois_px: dict[str, list[tuple[float, float, float, float]]] | None = None) -> int:
        """Store one sample's images (``{"left": ..., "right": ...}``), synced; returns the bytes written.
        ``rois_px``: per eye, the boxes a ``jpeg-roi`` store keeps losslessly (the detections)."""
        if sample_id < self.next_sample_id:
            raise DatasetError(f"{self.folder / IMAGES_DIR}: sample {sample_id} stored already (next "
                               f"{self.next_sample_id})")
        rois = rois_px or {}
        return self.append_encoded(sample_id, {eye: self.codec.encode(images_bgr[eye], rois.get(eye, ()))
                                               for eye in EYES})

    def append_encoded(self, sample_id: int, payloads: dict[str, bytes]) -> int:
        """Store one sample's images already encoded with this store's codec (a copy between stores)."""
        if sample_id < self.next_sample_id:
            raise DatasetError(f"{self.folder / IMAGES_DIR}: sample {sample_id} stored already (next "
                               f"{self.next_sample_id})")
        n = 0
        for eye in EYES:
            payload = payloads[eye]
            fh = self._fh[eye]
            fh.write(_HEAD.pack(_MAGIC, int(sample_id), len(payload)) + payload + _CRC.pack(zlib.crc32(payload)))
            n += _HEAD.size + len(payload) + _CRC.size
        for fh in self._fh.values():
            fh.flush()
            os.fsync(fh.fileno())
        self.next_sample_id = int(sample_id) + 1
        self.bytes_written += n
        return n

    def close(self) -> None:
        for fh in self._fh.values():
            if not fh.closed:
                fh.close()

    def __enter__(self) -> ImageStoreWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ImageStore:
    """Reads the images kept beside a dataset: ``store.image(sample_id, "left")``."""

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder)
        info = _read_store_json(self.folder)
        self.codec = ImageCodec(name=str(info.get("name")), quality=int(info.get("quality", DEFAULT_QUALITY)))
        self._index: dict[str, dict[int, _Record]] = {}
        for eye in EYES:
            records, _ = _scan(self.folder / IMAGES_DIR / f"{eye}{STREAM_SUFFIX}")
            self._index[eye] = {r.sample_id: r for r in records}

    def sample_ids(self) -> list[int]:
        """Samples with both images, in order."""
        return sorted(set(self._index["left"]) & set(self._index["right"]))

    def __contains__(self, sample_id: int) -> bool:
        return all(int(sample_id) in self._index[eye] for eye in EYES)

    def __len__(self) -> int:
        return len(self.sample_ids())

    def payload(self, sample_id: int, eye: str) -> bytes:
        try:
            r = self._index[eye][int(sample_id)]
        except KeyError:
            raise DatasetError(f"{self.folder / IMAGES_DIR}: no {eye} image of sample {sample_id}") from None
        with (self.folder / IMAGES_DIR / f"{eye}{STREAM_SUFFIX}").open("rb") as fh:
            fh.seek(r.offset)
            return fh.read(r.length)

    def image(self, sample_id: int, eye: str) -> np.ndarray:
        return self.codec.decode(self.payload(sample_id, eye))

    def pair(self, sample_id: int) -> dict[str, np.ndarray]:
        return {eye: self.image(sample_id, eye) for eye in EYES}

    def pairs(self) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        for sid in self.sample_ids():
            yield sid, self.pair(sid)

    def size_bytes(self) -> int:
        return sum((self.folder / IMAGES_DIR / f"{eye}{STREAM_SUFFIX}").stat().st_size for eye in EYES)
