"""The middleware settings every wpmec process runs with, in one place (no rclpy import)."""
from __future__ import annotations

from pathlib import Path

#: The Fast DDS XML profile of the graph (why: see its comments).
FASTDDS_PROFILE = Path(__file__).with_name("fastdds.xml")

#: Environment variables that load it (Fast DDS 2.x reads the first, 3.x the second).
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def middleware_environment(env: dict[str, str]) -> dict[str, str]:
    """``env`` with the graph's Fast DDS profile, unless the user already chose one."""
    out = dict(env)
    if not any(out.get(v) for v in PROFILE_VARIABLES):
        for v in PROFILE_VARIABLES:
            out[v] = str(FASTDDS_PROFILE)
    return out


if __name__ == "__main__":   # the container entrypoint asks where the profile is installed
    print(FASTDDS_PROFILE)
