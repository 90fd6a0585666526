"""DDS environment of every process crog_ros starts: loopback only, a private domain, and the
Fast DDS profile that carries camera-sized messages (config/fastdds.xml)."""
from __future__ import annotations

import os

from crog_ros import package_root

PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def fastdds_profile() -> str:
    return str(package_root() / "config" / "fastdds.xml")


def loopback_env(domain_id: int | None = None, base: dict | None = None) -> dict:
    """A copy of `base` (default os.environ) for a ROS process that must stay on this host.

    A profile file the user already set is kept; otherwise ours is used, since without it
    best-effort 640x480 images are mostly lost on loopback.
    """
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    if not any(env.get(v) for v in PROFILE_VARS):
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = fastdds_profile()
    return env
