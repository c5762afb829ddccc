"""The ego camera: image size, field of view, intrinsics K, mount and poses in the world frame."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

MIN_WIDTH, MIN_HEIGHT = 32, 16


def parse_size(text: str) -> tuple[int, int]:
    """'512x256' -> (512, 256); raises ValueError naming the text and the expected form."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not match:
        raise ValueError(f"size must be WxH in pixels, like 512x256; got {text!r}")
    width, height = int(match.group(1)), int(match.group(2))
    if width < MIN_WIDTH or height < MIN_HEIGHT:
        raise ValueError(f"size {width}x{height} is too small; the smallest is {MIN_WIDTH}x{MIN_HEIGHT}")
    if width > 4096 or height > 4096:
        raise ValueError(f"size {width}x{height} is too large; the largest is 4096x4096")
    return width, height


@dataclass(frozen=True)
class Camera:
    """A pinhole camera mounted on the ego, looking along its heading."""

    width: int = 512
    height: int = 256
    # horizontal field of view [deg]
    fov_deg: float = 90.0
    # mount: height above the road, and forward of the vehicle's box centre [m]
    mount_height_m: float = 1.5
    mount_forward_m: float = 0.6
    # how far the mount tilts the camera down [deg] (negative: up); the one place a pitch is
    # positive downwards: everything after the pose works in view_elevation_rad, positive up
    pitch_deg: float = 0.0
    near_m: float = 0.3
    far_m: float = 600.0

    def __post_init__(self) -> None:
        if self.width < MIN_WIDTH or self.height < MIN_HEIGHT:
            raise ValueError(
                f"camera size {self.width}x{self.height} is too small; "
                f"the smallest is {MIN_WIDTH}x{MIN_HEIGHT}"
            )
        if not 10.0 <= self.fov_deg <= 170.0:
            raise ValueError(f"fov_deg must be in [10, 170], got {self.fov_deg}")
        if not 0.3 <= self.mount_height_m <= 10.0:
            raise ValueError(f"mount_height_m must be in [0.3, 10], got {self.mount_height_m}")
        if not 0 < self.near_m < self.far_m:
            raise ValueError(f"need 0 < near_m < far_m, got {self.near_m}, {self.far_m}")

    @property
    def fx(self) -> float:
        return self.width / 2.0 / math.tan(math.radians(self.fov_deg) / 2.0)

    @property
    def yfov_rad(self) -> float:
        """Vertical field of view, for square pixels."""
        return 2.0 * math.atan(self.height / 2.0 / self.fx)

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsics: square pixels, principal point at the image centre."""
        return np.array(
            [[self.fx, 0.0, self.width / 2.0], [0.0, self.fx, self.height / 2.0], [0.0, 0.0, 1.0]]
        )

    def pose(self, x: float, y: float, yaw_rad: float) -> np.ndarray:
        """4x4 world-from-camera (OpenGL axes: x right, y up, looking down -z) for an ego box centre."""
        fwd = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
        pitch = math.radians(self.pitch_deg)
        look = fwd * math.cos(pitch) + np.array([0.0, 0.0, -math.sin(pitch)])
        right = np.array([math.sin(yaw_rad), -math.cos(yaw_rad), 0.0])
        up = np.cross(right, look)
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2] = right, up, -look
        m[:3, 3] = [x + fwd[0] * self.mount_forward_m, y + fwd[1] * self.mount_forward_m, self.mount_height_m]
        return m

    @staticmethod
    def view_elevation_rad(pose: np.ndarray) -> float:
        """How far above the horizon a pose looks [rad]: positive looking up. The sky, fog and
        weather take this (so a camera with pitch_deg = 10 looks at elevation -10 degrees)."""
        return math.asin(float(np.clip(-pose[2, 2], -1.0, 1.0)))

    def project(self, pose: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> pixel coordinates (N, 2) (u right, v down) and depth along the view [m]."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        cam = (points - pose[:3, 3]) @ pose[:3, :3]  # into camera axes
        depth = -cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * cam[:, 0] / depth + self.width / 2.0
            v = -self.fx * cam[:, 1] / depth + self.height / 2.0
        return np.column_stack([u, v]), depth

    def to_dict(self) -> dict:
        return {
            "width": self.width,
            "height": self.height,
            "fov_deg": self.fov_deg,
            "K": self.K.tolist(),
            "mount": {
                "height_m": self.mount_height_m,
                "forward_m": self.mount_forward_m,
                "pitch_deg": self.pitch_deg,
            },
            "near_m": self.near_m,
            "far_m": self.far_m,
        }
