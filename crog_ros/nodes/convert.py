"""Message <-> domain conversions shared by the nodes (message types only, no rclpy).

Keeping these out of the node classes means every encoding rule is tested without DDS.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CameraInfo, Image

from crog_ros.camera import PinholeCamera, depth_to_metres

COLOR_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = ("32FC1", "16UC1")


class ImageError(ValueError):
    """An image message that cannot be used (encoding, size, step, buffer length)."""


def stamp_to_sec(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float) -> Time:
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


def _pixels(msg: Image, dtype, channels: int) -> np.ndarray:
    itemsize = np.dtype(dtype).itemsize
    row = msg.width * channels * itemsize
    if msg.height == 0 or msg.width == 0:
        raise ImageError("empty image (0 rows or columns)")
    if msg.step < row:
        raise ImageError(f"step {msg.step} is smaller than a row of {row} bytes")
    if len(msg.data) < msg.step * msg.height:
        raise ImageError(f"data has {len(msg.data)} bytes, expected {msg.step * msg.height}")
    buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)[: msg.step * msg.height]
    rows = buf.reshape(msg.height, msg.step)[:, :row]
    big = bool(msg.is_bigendian)
    arr = rows.copy().view(np.dtype(dtype).newbyteorder(">" if big else "<"))
    shape = (msg.height, msg.width, channels) if channels > 1 else (msg.height, msg.width)
    return arr.reshape(shape).astype(dtype, copy=False)


def color_from_msg(msg: Image) -> np.ndarray:
    """RGB uint8 (H, W, 3) from an rgb8 or bgr8 image."""
    if msg.encoding not in COLOR_ENCODINGS:
        raise ImageError(f"unsupported colour encoding '{msg.encoding}' (use rgb8 or bgr8)")
    img = _pixels(msg, np.uint8, 3)
    return np.ascontiguousarray(img[..., ::-1]) if msg.encoding == "bgr8" else img


def depth_from_msg(msg: Image) -> np.ndarray:
    """Depth in metres, float32 (H, W), 0 = invalid, from 32FC1 (m) or 16UC1 (mm)."""
    if msg.encoding == "32FC1":
        raw = _pixels(msg, np.float32, 1)
    elif msg.encoding == "16UC1":
        raw = _pixels(msg, np.uint16, 1)
    else:
        raise ImageError(f"unsupported depth encoding '{msg.encoding}' (use 32FC1 or 16UC1)")
    return depth_to_metres(raw, msg.encoding)


def image_msg(array: np.ndarray, encoding: str, header=None) -> Image:
    """Image message from a numpy array (rgb8, mono8, 32FC1, 16UC1, 32SC1)."""
    array = np.ascontiguousarray(array)
    msg = Image()
    if header is not None:
        msg.header = header
    msg.height, msg.width = array.shape[:2]
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = array.strides[0]
    msg.data = array.tobytes()
    return msg


def camera_from_info(info: CameraInfo) -> PinholeCamera:
    """Pinhole model of a CameraInfo; an uncalibrated one (K[0] == 0) is refused."""
    if info.k[0] <= 0 or info.k[4] <= 0:
        raise ValueError("camera_info is uncalibrated (fx or fy is 0)")
    if info.width == 0 or info.height == 0:
        raise ValueError("camera_info has no image size")
    return PinholeCamera.from_camera_info(info)


def camera_info_msg(cam: PinholeCamera, header=None) -> CameraInfo:
    info = CameraInfo(**cam.camera_info_fields())
    if header is not None:
        info.header = header
    return info
