"""The video camera: fixed orientation, following the dancer over the floor.

:class:`Camera` holds the camera path of a whole clip and the pinhole projection:
world points to pixels (:meth:`Camera.project`) and, because the camera never
rotates, the fixed floor geometry of every screen row (:meth:`Camera.ray_t`,
:meth:`Camera.row_z`, :meth:`Camera.row_dist`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

__all__ = ["Camera"]


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera pitched down by a fixed angle that only translates.

    Attributes
    ----------
    path : ndarray, shape (F, 3)
        World position of the camera on each frame (metres).
    f : float
        Focal length in pixels.
    sin_phi, cos_phi : float
        Sine and cosine of the downward pitch.
    cx, cy : float
        The image centre in pixels.
    horizon : float
        Screen row of the horizon (may be above the frame).
    """

    path: np.ndarray
    f: float
    sin_phi: float
    cos_phi: float
    cx: float
    cy: float
    horizon: float

    @classmethod
    def following(cls, positions: np.ndarray, fps: float, size: tuple[int, int],
                  figure_height: float, *, fov_deg: float = 40.0,
                  pitch_deg: float = 13.0) -> Camera:
        """The camera that keeps a dancer in view.

        It follows the root's floor position, Gaussian-smoothed over 0.7 s, from a
        distance that frames a figure of ``figure_height`` metres, looking at half
        its height.

        Parameters
        ----------
        positions : ndarray, shape (F, J, 3)
            World joint positions (metres, Y up); joint 0 is the root.
        fps : float
            Frames per second of ``positions``.
        size : (int, int)
            Frame width and height in pixels.
        figure_height : float
            The dancer's height in metres.
        fov_deg, pitch_deg : float
            Vertical field of view and downward pitch in degrees.
        """
        w, h = int(size[0]), int(size[1])
        root = positions[:, 0]
        sigma = max(1.0, 0.7 * fps)
        tx = gaussian_filter1d(root[:, 0], sigma, mode="nearest")
        tz = gaussian_filter1d(root[:, 2], sigma, mode="nearest")
        f = float((h / 2) / np.tan(np.radians(fov_deg) / 2))
        phi = np.radians(pitch_deg)
        sin_phi, cos_phi = float(np.sin(phi)), float(np.cos(phi))
        dist = 1.12 * figure_height / np.tan(np.radians(fov_deg) / 2)
        look_y = 0.52 * figure_height
        path = np.stack([tx, np.full_like(tx, look_y + dist * sin_phi),
                         tz + dist * cos_phi], axis=1)
        cx, cy = (w - 1) / 2, (h - 1) / 2
        return cls(path, f, sin_phi, cos_phi, cx, cy, cy - f * np.tan(phi))

    def project(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates and depth of world points, frame by frame.

        Parameters
        ----------
        positions : ndarray, shape (F, J, 3)
            World points of every frame of :attr:`path`.

        Returns
        -------
        u, v, z : ndarray, shape (F, J), float32
            Column and row in pixels, and depth in metres along the view direction
            (points behind the camera are projected as if 1 mm in front of it).
        """
        rel = positions - self.path[:, None, :]
        xc = rel[..., 0]
        yc = rel[..., 1] * self.cos_phi - rel[..., 2] * self.sin_phi
        zc = -rel[..., 1] * self.sin_phi - rel[..., 2] * self.cos_phi
        zc_safe = np.maximum(zc, 1e-3)
        u = (self.cx + self.f * xc / zc_safe).astype(np.float32)
        v = (self.cy - self.f * yc / zc_safe).astype(np.float32)
        return u, v, zc.astype(np.float32)

    def ray_t(self, v: np.ndarray) -> np.ndarray:
        """Ray parameter at which pixel row ``v`` meets the floor, per unit camera height."""
        b = -(v - self.cy) / self.f
        dy = -self.sin_phi + b * self.cos_phi
        with np.errstate(divide="ignore"):
            return np.where(dy < -1e-9, -1.0 / np.minimum(dy, -1e-9), np.inf)

    def row_z(self, v: np.ndarray, cam_y: float) -> np.ndarray:
        """Floor z (relative to the camera) seen by row ``v`` from height ``cam_y``."""
        b = -(v - self.cy) / self.f
        t = self.ray_t(v) * cam_y
        return -t * (self.cos_phi + b * self.sin_phi)

    def row_dist(self, v: np.ndarray, cam_y: float) -> np.ndarray:
        """Horizontal distance from the camera of the floor seen by row ``v``."""
        return -self.row_z(v, cam_y)
