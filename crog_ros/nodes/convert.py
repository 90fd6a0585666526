"""Message <-> domain conversions shared by the nodes (message types only, no rclpy).

Keeping these out of the node classes means every encoding rule is tested without DDS.
"""
from __future__ import annotations

import array as _array

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped
from sensor_msgs.msg import CameraInfo, Image

from crog_msgs.msg import Grasp
from crog_ros.camera import PinholeCamera, depth_to_metres
from crog_ros.transforms import matrix_to_pose7

COLOR_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = ("32FC1", "16UC1")


class ImageError(ValueError):
    """An image message that cannot be used (encoding, size, step, buffer length)."""


def stamp_to_sec(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float) -> Time:
    # Round the whole time to nanoseconds first: a sum of physics steps lands just below a
    # whole second (14.9999999999995), whose fraction rounds up to a full 1e9 ns.
    ns = int(round(float(t) * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def check_image(msg: Image, encodings: tuple[str, ...], what: str) -> None:
    """ImageError unless ``msg`` has one of ``encodings`` and a consistent size, step and
    buffer: what a frame buffer checks on receipt, without touching the pixels."""
    if msg.encoding not in encodings:
        raise ImageError(f"unsupported {what} encoding '{msg.encoding}' (use "
                         f"{' or '.join(encodings)})")
    channels, dtype = _LAYOUT[msg.encoding]
    _check_size(msg, np.dtype(dtype).itemsize * channels)


_LAYOUT = {"rgb8": (3, np.uint8), "bgr8": (3, np.uint8), "mono8": (1, np.uint8),
           "32FC1": (1, np.float32), "16UC1": (1, np.uint16), "32SC1": (1, np.int32)}


def _check_size(msg: Image, pixel_bytes: int) -> int:
    row = msg.width * pixel_bytes
    if msg.height == 0 or msg.width == 0:
        raise ImageError("empty image (0 rows or columns)")
    if msg.step < row:
        raise ImageError(f"step {msg.step} is smaller than a row of {row} bytes")
    if len(msg.data) < msg.step * msg.height:
        raise ImageError(f"data has {len(msg.data)} bytes, expected {msg.step * msg.height}")
    return row


def _pixels(msg: Image, dtype, channels: int, copy: bool = True) -> np.ndarray:
    """The pixels of ``msg``: a contiguous array of their own (``copy``), or a read-only view
    of the message's buffer (no copy at all; it lives as long as the message)."""
    itemsize = np.dtype(dtype).itemsize
    row = _check_size(msg, channels * itemsize)
    buf = np.frombuffer(msg.data, dtype=np.uint8)[: msg.step * msg.height]
    rows = buf.reshape(msg.height, msg.step)[:, :row]
    big = bool(msg.is_bigendian)
    arr = rows.view(np.dtype(dtype).newbyteorder(">" if big else "<"))
    shape = (msg.height, msg.width, channels) if channels > 1 else (msg.height, msg.width)
    arr = arr.reshape(shape)
    if copy or arr.dtype != np.dtype(dtype):  # another byte order: astype copies anyway
        return np.array(arr, dtype=dtype, order="C")
    arr.flags.writeable = False
    return arr


def color_from_msg(msg: Image, copy: bool = True) -> np.ndarray:
    """RGB uint8 (H, W, 3) from an rgb8 or bgr8 image. ``copy=False``: an rgb8 image as a
    read-only view of the message's buffer (bgr8 is always converted)."""
    if msg.encoding not in COLOR_ENCODINGS:
        raise ImageError(f"unsupported colour encoding '{msg.encoding}' (use rgb8 or bgr8)")
    if msg.encoding == "bgr8":
        return np.ascontiguousarray(_pixels(msg, np.uint8, 3, copy=False)[..., ::-1])
    return _pixels(msg, np.uint8, 3, copy=copy)


def depth_from_msg(msg: Image) -> np.ndarray:
    """Depth in metres, float32 (H, W), 0 = invalid, from 32FC1 (m) or 16UC1 (mm)."""
    if msg.encoding == "32FC1":
        raw = _pixels(msg, np.float32, 1, copy=False)
    elif msg.encoding == "16UC1":
        raw = _pixels(msg, np.uint16, 1, copy=False)
    else:
        raise ImageError(f"unsupported depth encoding '{msg.encoding}' (use 32FC1 or 16UC1)")
    return depth_to_metres(raw, msg.encoding)  # a new array (invalid pixels set to 0)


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
    # one copy, numpy buffer -> the message's array.array (bytes would be copied twice)
    data = _array.array("B")
    data.frombytes(array.reshape(-1).view(np.uint8))
    msg.data = data
    return msg


def mask_msg(mask: np.ndarray, header=None) -> Image:
    """mono8 image of a boolean mask: 255 = object, 0 = background."""
    return image_msg(np.asarray(mask, bool).view(np.uint8) * np.uint8(255), "mono8", header)


def mask_from_msg(msg: Image) -> np.ndarray:
    """Boolean (H, W) mask of a mono8 image (any non-zero pixel is the object)."""
    if msg.encoding != "mono8":
        raise ImageError(f"mask encoding {msg.encoding!r}, expected mono8")
    return _pixels(msg, np.uint8, 1, copy=False) > 0


def int32_from_msg(msg: Image) -> np.ndarray:
    """int32 (H, W) of a 32SC1 image (the sim's instance segmentation)."""
    if msg.encoding != "32SC1":
        raise ImageError(f"segmentation encoding {msg.encoding!r}, expected 32SC1")
    return _pixels(msg, np.int32, 1)


def grasp_msgs(rows: np.ndarray) -> list[Grasp]:
    """crog_msgs/Grasp list of decode rows [cx, cy, width, height, angle, quality]."""
    return [Grasp(x=float(g[0]), y=float(g[1]), width=float(g[2]), height=float(g[3]),
                  angle=float(g[4]), quality=float(g[5])) for g in rows]


def grasps_from_msgs(grasps) -> np.ndarray:
    """(N, 6) rows [cx, cy, width, height, angle, quality] of crog_msgs/Grasp messages."""
    rows = [[g.x, g.y, g.width, g.height, g.angle, g.quality] for g in grasps]
    return np.array(rows, float).reshape(len(rows), 6)


def pose_msg(T: np.ndarray) -> Pose:
    """geometry_msgs/Pose of a 4x4 homogeneous transform."""
    return pose7_msg(matrix_to_pose7(T))


def pose7_msg(pose7) -> Pose:
    """geometry_msgs/Pose of [x y z qx qy qz qw]."""
    x, y, z, qx, qy, qz, qw = (float(v) for v in pose7)
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = x, y, z
    o = pose.orientation
    o.x, o.y, o.z, o.w = qx, qy, qz, qw
    return pose


def pose7_from_msg(pose: Pose) -> tuple[float, ...]:
    """(x, y, z, qx, qy, qz, qw) of a geometry_msgs/Pose."""
    p, o = pose.position, pose.orientation
    return (p.x, p.y, p.z, o.x, o.y, o.z, o.w)


def pose_stamped_msg(T: np.ndarray, frame_id: str, stamp: Time) -> PoseStamped:
    out = PoseStamped(pose=pose_msg(T))
    out.header.frame_id, out.header.stamp = frame_id, stamp
    return out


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
