"""The images of a folder, in the order their names number them.

Every reader of an image folder takes its files from here (``walkaid run`` and ``replay`` of a
folder as a camera, ``adapt``, ``tune``, the dataset importers), so they agree on which files
are images and in what order: ``frame2.jpg`` before ``frame10.jpg``, as ffmpeg's ``%d`` and most
cameras number them (a plain sort put ``frame10`` to ``frame19`` after ``frame1``, and every
time in a hazards file or an ``--exclude`` then named other frames).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from walkaid.errors import UserError, utf8_path

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"})


def name_order(path: Path) -> list:
    """A sort key: the name's runs of digits compared as numbers, the rest as text."""
    parts = re.split(r"([0-9]+)", path.name)  # text, digits, text, ...: the digits at the odd places
    return [int(part) if i % 2 else part for i, part in enumerate(parts)]


def image_files(folder: Path) -> list[Path]:
    """The images in ``folder`` (not its subfolders), in :func:`name_order`. A hidden file is not one
    of them: a Mac copying ``frame1.jpg`` to a USB stick leaves ``._frame1.jpg``, which is no image."""
    return sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
                   and p.is_file()), key=name_order)


JPEG_SUFFIXES = frozenset({".jpg", ".jpeg"})
JPEG_END = b"\xff\xd9"  # the end-of-image marker; inside a JPEG's coded data 0xFF is never followed by 0xD9


def jpeg_complete(data: bytes) -> bool:
    """Whether a JPEG's coded data reaches its end marker.

    The header segments are stepped over by their lengths (an EXIF thumbnail carries an end marker of
    its own), then the marker is looked for after the first scan begins. What follows it is not looked
    at: a phone's motion photo appends a video there. Bytes that are no JPEG are left to the decoder.
    """
    if data[:2] != b"\xff\xd8":
        return True
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:  # stray bytes before a marker: libjpeg skips them (with a warning), so does this
            i = data.find(b"\xff", i)
            if i == -1:
                return False
            continue
        marker = data[i + 1]
        if marker == 0xFF:  # a fill byte before a marker
            i += 1
            continue
        if marker in (0x01, 0xD8) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        length = int.from_bytes(data[i + 2 : i + 4], "big")
        if marker == 0xDA:  # start of scan: the coded data follows its header
            return data.find(JPEG_END, i + 2 + length) != -1
        i += 2 + length
    return False


def read_image(path: Path) -> np.ndarray:
    """The image as BGR uint8; UserError, naming the file, for one that cannot be read or a JPEG cut short
    (OpenCV decodes those with their missing rows grey, and a model reads them as a view)."""
    import cv2

    path = Path(utf8_path(path))  # a name that is not UTF-8 is refused: the console and the logs cannot print it
    try:
        data = path.read_bytes()  # read once: decoded, and a JPEG's end looked for
    except OSError as exc:
        raise UserError(f"{path}: cannot read the image ({exc.strerror or exc})") from None
    if path.suffix.lower() in JPEG_SUFFIXES and not jpeg_complete(data):  # decoded, its missing rows grey
        raise UserError(f"{path}: a JPEG cut short (it ends before its end marker: copied or written only in part)")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None  # EXIF-turned, as imread
    if image is None:
        raise UserError(f"{path}: cannot read the image (damaged or not an image)")
    return image
