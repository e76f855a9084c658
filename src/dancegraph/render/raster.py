"""A small vectorised software rasteriser for the dance video.

The scene is drawn with numpy only, frame by frame, into a ``uint8`` RGB buffer:

* a static sky/floor gradient with distance fog (computed once);
* an anti-aliased floor grid. The camera keeps a fixed orientation (it only
  translates to follow the dancer), so every floor row has a fixed distance: lines of
  constant z are exact per-row box-filter coverages, lines of constant x are a few
  pixels per row per line;
* a soft shadow: each bone projected straight down onto the floor as a blurred
  capsule whose penumbra widens and fades with the bone's height, evaluated at a
  reduced resolution over the shadow's screen rectangle and upsampled;
* an expanding light ring on the floor under the dancer on every beat;
* the figure: one shaded capsule per bone, rendered as a screen-space impostor
  (distance field to the projected segment, a per-pixel sphere-like normal, Lambert
  and Blinn lighting, a rim term), anti-aliased at the edge, drawn back to front
  (painter's algorithm by mean depth) *and* z-tested per pixel so crossing limbs
  occlude correctly;
* a beat indicator (a glowing disc in the top-right corner that flashes and swells on
  every beat) and a timeline strip with the beats marked.

All geometry of the whole clip (forward kinematics, camera path, projections) is
computed up front, vectorised over frames; the per-frame loop only rasterises.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from PIL import Image

from ..motion.kinematics import forward_kinematics
from ..motion.skeleton import Motion, Skeleton

__all__ = ["BoneStyle", "bone_styles", "Scene"]

# Colours (sRGB 0-255).
_SKY_TOP = np.array([26, 30, 44], np.float32)
_SKY_HORIZON = np.array([74, 82, 104], np.float32)
_FLOOR_NEAR = np.array([58, 60, 70], np.float32)
_FLOOR_FAR = _SKY_HORIZON
_GRID = np.array([150, 156, 176], np.float32)
_RING = np.array([255, 214, 110], np.float32)
_BEAT_ON = np.array([255, 222, 96], np.float32)
_DOWNBEAT_ON = np.array([255, 120, 150], np.float32)
_BEAT_OFF = np.array([70, 72, 92], np.float32)

_RGB = np.dtype("V3")  # one packed RGB pixel

_SHIRT = (214, 74, 64)
_SKIN = (232, 190, 156)
_TROUSERS = (52, 72, 136)
_SHOES = (44, 44, 52)


@dataclass(frozen=True)
class BoneStyle:
    """How one bone is drawn.

    Attributes
    ----------
    parent, child : int
        Joint indices of the bone's two ends.
    radius : float
        Capsule radius in metres.
    colour : tuple of float
        Base colour, sRGB 0-255.
    shrink : float
        Fraction by which both ends are pulled towards the middle (a head is a
        near-sphere around its bone).
    shadow : bool
        Whether the bone casts a shadow (tiny finger bones do not).
    """

    parent: int
    child: int
    radius: float
    colour: tuple[float, float, float]
    shrink: float = 0.0
    shadow: bool = True


def _clamp(a, lo, hi, out=None):
    """``np.clip`` without its Python-level overhead (two ufunc calls)."""
    r = np.maximum(a, lo, out=out)
    if isinstance(r, np.ndarray):
        return np.minimum(r, hi, out=r)
    return np.minimum(r, hi)


def _tint(colour: tuple[int, int, int], k: float) -> tuple[float, float, float]:
    return tuple(float(min(255.0, c * k)) for c in colour)  # type: ignore[return-value]


def bone_styles(skeleton: Skeleton) -> list[BoneStyle]:
    """Radius and colour of every drawable bone of ``skeleton``, from its rest pose.

    The spine chain is the path from the root to the highest end site; other chains
    hanging off it are legs (they reach below the root) or arms. Radii taper along
    each limb; the top bone of the spine is the head. Works for any hierarchy (CMU,
    common BVH naming, or none), since it only looks at the geometry.

    Parameters
    ----------
    skeleton : Skeleton

    Returns
    -------
    list of BoneStyle
        One per bone with non-zero rest length, in joint order.
    """
    rest = skeleton.rest_positions()
    parents = skeleton.parents
    n = skeleton.n_joints
    if n < 2:
        return []
    height = skeleton.height()
    if not height > 0:
        height = float(np.ptp(rest, axis=0).max()) or 1.75
    s = height / 1.75
    floor_y = rest[:, 1].min()
    rel_y = (rest[:, 1] - floor_y) / height

    children: list[list[int]] = [[] for _ in range(n)]
    for j in range(1, n):
        children[int(parents[j])].append(j)
    leaves = [j for j in range(n) if not children[j]]
    top = max(leaves, key=lambda j: rest[j, 1])
    spine: list[int] = []
    j = top
    while j >= 0:
        spine.append(j)
        j = int(parents[j])
    spine_set = set(spine)

    # For each joint: the spine joint its limb hangs from, and the chain length to it.
    attach = np.full(n, -1)
    dist = np.zeros(n)
    for j in range(n):
        if j in spine_set:
            attach[j] = j
        else:
            p = int(parents[j])
            attach[j] = attach[p]
            dist[j] = dist[p] + float(np.linalg.norm(skeleton.offsets[j]))
    # Per limb (keyed by its first joint below the spine): length and lowest point.
    limb_of = np.full(n, -1)
    for j in range(n):
        if j in spine_set:
            continue
        p = int(parents[j])
        limb_of[j] = j if p in spine_set else limb_of[p]
    limb_len: dict[int, float] = {}
    limb_low: dict[int, float] = {}
    limb_x: dict[int, float] = {}
    for j in range(n):
        if limb_of[j] < 0:
            continue
        k = int(limb_of[j])
        limb_len[k] = max(limb_len.get(k, 0.0), dist[j])
        limb_low[k] = min(limb_low.get(k, np.inf), rest[j, 1])
        limb_x[k] = limb_x.get(k, 0.0) + rest[j, 0] - rest[0, 0]

    # Small extremities (a hand of five finger bones, say) become one capsule from the
    # extremity's root joint to its farthest descendant.
    descendants: list[list[int]] = [[] for _ in range(n)]
    for j in range(n - 1, 0, -1):
        p = int(parents[j])
        descendants[p].extend([j, *descendants[j]])
    merged: dict[int, int] = {}  # bone child joint -> replacement end joint
    skip: set[int] = set()
    for j in range(1, n):
        if j in spine_set or j in skip or not descendants[j] or len(children[j]) < 2:
            continue
        ext = np.linalg.norm(rest[descendants[j]] - rest[j], axis=1)
        if ext.max() <= 0.1 * height:
            far = descendants[j][int(np.argmax(ext))]
            merged[j] = far
            skip.update(descendants[j])

    # The head: the highest spine joint whose whole subtree (eyes, a head-top end
    # site...) stays within 0.085 of the height; drawn as one near-sphere from it to
    # its farthest descendant.
    head = int(parents[top]) if parents[top] >= 0 else top
    while parents[head] > 0:
        up = int(parents[head])
        ext = np.linalg.norm(rest[descendants[up]] - rest[up], axis=1).max()
        if ext > 0.085 * height:
            break
        head = up
    head_far = top
    if descendants[head]:
        ext = np.linalg.norm(rest[descendants[head]] - rest[head], axis=1)
        head_far = descendants[head][int(np.argmax(ext))]
        skip.update(descendants[head])

    pairs: list[tuple[int, int]] = []
    for j0 in range(1, n):
        if j0 in skip:
            continue
        pairs.append((int(parents[j0]), j0))
        if j0 in merged:
            pairs.append((j0, merged[j0]))
        if j0 == head and head_far != head:
            pairs.append((head, head_far))

    styles: list[BoneStyle] = []
    for p, j in pairs:
        length = float(np.linalg.norm(rest[j] - rest[p]))
        if length < 1e-3 * height:
            continue
        if p == head and j == head_far:
            styles.append(BoneStyle(p, j, 0.092 * s, _SKIN, shrink=0.42))
            continue
        if j in spine_set:
            if rel_y[p] > 0.8:
                styles.append(BoneStyle(p, j, 0.05 * s, _SKIN))
            else:
                styles.append(BoneStyle(p, j, 0.115 * s, _SHIRT))
            continue
        k = int(limb_of[j])
        frac = dist[p] / max(limb_len[k], 1e-9)
        side = 1.08 if limb_x[k] > 0 else 0.92
        is_leg = limb_low[k] < rest[0, 1] - 0.2 * height
        tiny = length < 0.05 * height
        if is_leg:
            radius = 0.074 * s * (1.0 - 0.45 * frac)
            colour = _SHOES if frac > 0.86 else _TROUSERS
        else:
            radius = 0.05 * s * (1.0 - 0.45 * frac)
            colour = _SKIN if frac > 0.45 else _SHIRT
        styles.append(BoneStyle(p, j, radius, _tint(colour, side), shadow=not tiny))
    return styles


def _box_coverage(lo: np.ndarray, hi: np.ndarray, width: float) -> np.ndarray:
    """Fraction of ``[lo, hi]`` covered by lines ``[k - w/2, k + w/2]`` for integer k."""

    def cum(q: np.ndarray) -> np.ndarray:
        q = q + width / 2
        fl = np.floor(q)
        return fl * width + np.minimum(q - fl, width)

    span = np.maximum(hi - lo, 1e-9)
    return np.clip((cum(hi) - cum(lo)) / span, 0.0, 1.0)


class Scene:
    """Everything needed to rasterise the frames of one clip.

    Parameters
    ----------
    motion : Motion
        The motion, already at the video frame rate (one video frame per motion frame).
    size : (int, int)
        Frame width and height in pixels.
    beats : ndarray
        Beat times in seconds.
    downbeats : ndarray, optional
        Downbeat times in seconds (drawn in a second colour).
    strength : ndarray, optional
        Per-beat strength in [0, 1] (scales the pulse).

    Examples
    --------
    >>> from dancegraph.examples import example_beats, example_motion
    >>> scene = Scene(example_motion(), (160, 120), example_beats().times)
    >>> rgb = scene.frame(0)
    >>> rgb.shape, rgb.dtype
    ((120, 160, 3), dtype('uint8'))
    """

    fov_deg = 40.0
    pitch_deg = 13.0
    grid_width = 0.022  # metres
    fog_near = 6.0
    fog_far = 16.0
    pulse_tau = 0.16  # seconds
    shadow_dir = (0.38, 0.22)  # floor offset of a shadow per metre of height (x, z)

    def __init__(self, motion: Motion, size: tuple[int, int], beats: np.ndarray, *,
                 downbeats: np.ndarray | None = None,
                 strength: np.ndarray | None = None) -> None:
        self.width, self.height = int(size[0]), int(size[1])
        w, h = self.width, self.height
        self.fps = motion.fps
        self.n_frames = motion.n_frames
        self.styles = bone_styles(motion.skeleton)
        self._prepare_bones()
        sk_height = motion.skeleton.height() or 1.75
        self.sk_height = sk_height

        # -- camera: fixed orientation, follows the root's floor position smoothly.
        pos = forward_kinematics(motion)  # [F, J, 3]
        # The floor is y = 0. A file whose feet are far from it (a BVH in another
        # convention) is shifted so that its usual lowest point touches the floor.
        lowest = float(np.percentile(pos[..., 1].min(axis=1), 5)) if len(pos) else 0.0
        if abs(lowest) > 0.1 * sk_height:
            pos = pos - np.array([0.0, lowest, 0.0])
        self.floor_shift = lowest if abs(lowest) > 0.1 * sk_height else 0.0
        self.pos = pos
        root = pos[:, 0]
        from scipy.ndimage import gaussian_filter1d

        sigma = max(1.0, 0.7 * motion.fps)
        tx = gaussian_filter1d(root[:, 0], sigma, mode="nearest")
        tz = gaussian_filter1d(root[:, 2], sigma, mode="nearest")
        self.f = float((h / 2) / np.tan(np.radians(self.fov_deg) / 2))
        phi = np.radians(self.pitch_deg)
        self.sin_phi, self.cos_phi = float(np.sin(phi)), float(np.cos(phi))
        dist = 1.12 * sk_height / np.tan(np.radians(self.fov_deg) / 2)
        look_y = 0.52 * sk_height
        cam = np.stack([tx, np.full_like(tx, look_y + dist * self.sin_phi),
                        tz + dist * self.cos_phi], axis=1)
        self.cam = cam  # [F, 3]
        self.cx, self.cy = (w - 1) / 2, (h - 1) / 2

        # -- project all joints of all frames.
        rel = pos - cam[:, None, :]
        xc = rel[..., 0]
        yc = rel[..., 1] * self.cos_phi - rel[..., 2] * self.sin_phi
        zc = -rel[..., 1] * self.sin_phi - rel[..., 2] * self.cos_phi
        zc_safe = np.maximum(zc, 1e-3)
        self.u = (self.cx + self.f * xc / zc_safe).astype(np.float32)
        self.v = (self.cy - self.f * yc / zc_safe).astype(np.float32)
        self.z = zc.astype(np.float32)

        # -- floor geometry per screen row (fixed because the camera does not rotate).
        rows = np.arange(h, dtype=np.float64)
        self.horizon = self.cy - self.f * np.tan(phi)
        self._row_t = self._ray_t(rows)  # distance factor per row (inf above horizon)
        first = int(np.ceil(self.horizon + 1.0))
        self.floor_top = max(0, min(h, first))
        self._build_background()

        # -- beats.
        times = np.asarray(beats, dtype=np.float64).ravel()
        st = np.ones(len(times)) if strength is None else np.asarray(strength, np.float64).ravel()
        if st.shape != times.shape:
            st = np.ones(len(times))
        keep = np.isfinite(times)
        order = np.argsort(times[keep], kind="stable")
        self.beats = times[keep][order]
        self.strength = _clamp(np.nan_to_num(st[keep][order], nan=1.0), 0.0, 1.0)
        self.downbeats = np.asarray(downbeats if downbeats is not None else [], np.float64)
        t = np.arange(self.n_frames) / self.fps
        self.pulse, self.since_beat, self.is_down = self._pulses(t)
        self._build_indicator()
        self._build_timeline()

    # ------------------------------------------------------------------ geometry
    def _ray_t(self, v: np.ndarray) -> np.ndarray:
        """Ray parameter at which pixel row ``v`` meets the floor, per unit camera height."""
        b = -(v - self.cy) / self.f
        dy = -self.sin_phi + b * self.cos_phi
        with np.errstate(divide="ignore"):
            return np.where(dy < -1e-9, -1.0 / np.minimum(dy, -1e-9), np.inf)

    def _row_z(self, v: np.ndarray, cam_y: float) -> np.ndarray:
        """Floor z (relative to the camera) seen by row ``v``."""
        b = -(v - self.cy) / self.f
        t = self._ray_t(v) * cam_y
        return -t * (self.cos_phi + b * self.sin_phi)

    def _row_dist(self, v: np.ndarray, cam_y: float) -> np.ndarray:
        """Horizontal distance from the camera of the floor seen by row ``v``."""
        return -self._row_z(v, cam_y)

    # --------------------------------------------------------------- static parts
    def _build_background(self) -> None:
        h, w = self.height, self.width
        cam_y = float(self.cam[0, 1])
        self.cam_y = cam_y
        rows = np.arange(h, dtype=np.float64)
        bg = np.empty((h, 3), np.float32)
        sky_t = _clamp(rows / max(self.horizon, 1.0), 0, 1)[:, None]
        bg[:] = _SKY_TOP * (1 - sky_t) + _SKY_HORIZON * sky_t
        ft = self.floor_top
        if ft < h:
            d = self._row_dist(rows[ft:], cam_y)
            fog = _clamp((d - 2.0) / (self.fog_far - 2.0), 0, 1)[:, None] ** 0.7
            bg[ft:] = _FLOOR_NEAR * (1 - fog) + _FLOOR_FAR * fog
            # grid visibility per row: full up close, gone at fog_far.
            self._grid_fade = _clamp((self.fog_far - d) / (self.fog_far - self.fog_near),
                                      0, 1).astype(np.float32)
            # z-range of each row (for exact box-filter coverage of z-lines).
            self._row_zlo = self._row_z(rows[ft:] - 0.5, cam_y)
            self._row_zhi = self._row_z(rows[ft:] + 0.5, cam_y)
            # metres per pixel across each row.
            self._row_scale = self._ray_t(rows[ft:]) * cam_y / self.f
        # A soft vertical vignette. Every row is one colour, so a row crossed by a grid
        # line is one colour too.
        yy = (rows - self.cy) / h
        bg *= (1.0 - 0.35 * yy ** 2)[:, None]
        self._floor_rgb = bg[ft:].copy()
        self.background = np.ascontiguousarray(np.broadcast_to(
            _clamp(bg + 0.5, 0, 255).astype(np.uint8)[:, None, :], (h, w, 3)))
        # x-line window half-size in pixels, from the widest line (bottom row).
        if ft < h:
            hw_max = self.grid_width / 2 / self._row_scale[-1]
            self._xwin = int(np.ceil(hw_max + 1.5))
        else:
            self._xwin = 0

    def _pulses(self, t: np.ndarray):
        if len(self.beats) == 0:
            zeros = np.zeros_like(t)
            return zeros, np.full_like(t, np.inf), np.zeros(t.shape, bool)
        # A beat lights the frame nearest to it (up to half a frame early), so the
        # flash is never more than half a frame away from the sound.
        half = 0.5 / self.fps
        idx = np.searchsorted(self.beats, t + half - 1e-9, side="right") - 1
        valid = idx >= 0
        ci = np.maximum(idx, 0)
        since = np.where(valid, np.maximum(t - self.beats[ci], 0.0), np.inf)
        amp = 0.55 + 0.45 * self.strength[ci]
        pulse = np.where(valid, amp * np.exp(-since / self.pulse_tau), 0.0)
        if len(self.downbeats):
            near = np.abs(self.downbeats[None, :] - self.beats[ci][:, None]).min(axis=1)
            is_down = valid & (near < 0.05)
        else:
            is_down = np.zeros(t.shape, bool)
        return pulse.astype(np.float32), since, is_down

    def _build_indicator(self) -> None:
        h, w = self.height, self.width
        r_max = 0.075 * h
        cx, cy = w - 0.09 * h, 0.09 * h
        x0, x1 = int(max(0, cx - r_max - 2)), int(min(w, cx + r_max + 3))
        y0, y1 = int(max(0, cy - r_max - 2)), int(min(h, cy + r_max + 3))
        self._ind_box = (y0, y1, x0, x1)
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        self._ind_d = np.sqrt((xx - cx) ** 2 + (yy - cy) ** 2)
        self._ind_r0 = 0.032 * h
        self._ind_grow = 0.022 * h
        self.indicator_centre = (cx, cy)
        self._ind_cache: dict[tuple[int, bool], tuple[np.ndarray, np.ndarray]] = {}
        self.indicator_radius = self._ind_r0

    def _build_timeline(self) -> None:
        h, w = self.height, self.width
        th = max(3, int(round(h * 0.008)))
        y1 = h - max(2, int(round(h * 0.012)))
        self._tl_rows = (y1 - th, y1)
        x0, x1 = int(0.03 * w), int(0.97 * w)
        self._tl_cols = (x0, x1)
        dur = max(self.n_frames / self.fps, 1e-9)
        strip = np.zeros((th, x1 - x0, 3), np.float32)
        strip[:] = [60, 64, 84]
        played = strip.copy()
        played[:] = [120, 128, 170]
        xs = x0 + (self.beats / dur) * (x1 - x0)
        for x in xs[(xs >= x0) & (xs < x1)]:
            c = int(x) - x0
            strip[:, c] = [150, 150, 110]
            played[:, c] = [255, 222, 96]
        self._tl_rest = strip.astype(np.uint8)
        self._tl_played = played.astype(np.uint8)

    # ------------------------------------------------------------------ drawing
    def frame(self, i: int, out: np.ndarray | None = None) -> np.ndarray:
        """Rasterise frame ``i`` into ``out`` (``[H, W, 3]`` uint8, allocated if None)."""
        if out is None:
            out = np.empty((self.height, self.width, 3), np.uint8)
        np.copyto(out, self.background)
        cam = self.cam[i]
        if self.floor_top < self.height:
            self._draw_grid(out, cam)
            self._draw_shadow(out, i, cam)
        self._draw_figure(out, i)
        self._draw_indicator(out, i)
        self._draw_timeline(out, i)
        return out

    def _draw_grid(self, out: np.ndarray, cam: np.ndarray) -> None:
        ft = self.floor_top
        fade = self._grid_fade
        # Lines of constant z: exact coverage of each row's z-range.
        cz = _box_coverage(self._row_zlo + cam[2], self._row_zhi + cam[2], self.grid_width)
        cz = (cz * fade).astype(np.float32)
        rows = np.flatnonzero(cz > 1.0 / 255)
        if len(rows):
            a = cz[rows][:, None]
            colour = self._floor_rgb[rows] * (1 - a) + _GRID * a + 0.5
            out[ft + rows] = colour.astype(np.uint8)[:, None, :]
        # Lines of constant x: a few pixels per row per line, only the lines on screen.
        vis = np.flatnonzero(fade > 0)
        if not len(vis) or not self._xwin:
            return
        hw_all = (self.grid_width / 2) / self._row_scale[vis]
        thin = hw_all <= 1.0  # far rows: a line touches at most 4 pixels
        for rows, win in ((vis[thin], 2), (vis[~thin], self._xwin)):
            if len(rows):
                self._draw_x_lines(out, cam, rows, win)

    def _draw_x_lines(self, out: np.ndarray, cam: np.ndarray, rows: np.ndarray,
                      win: int) -> None:
        ft, w = self.floor_top, self.width
        scale = self._row_scale[rows]  # metres per pixel
        half = (w / 2 + win + 1) * scale
        k_lo = np.ceil(cam[0] - half)
        count = (np.floor(cam[0] + half) - k_lo + 1).astype(np.intp)
        count = np.maximum(count, 0)
        total = int(count.sum())
        if not total:
            return
        rid = np.repeat(np.arange(len(rows)), count)
        k = k_lo[rid] + (np.arange(total) - np.repeat(np.cumsum(count) - count, count))
        sc = scale[rid]
        uc = (self.cx + (k - cam[0]) / sc).astype(np.float32)  # line centres (px)
        hw = ((self.grid_width / 2) / sc).astype(np.float32)
        offs = np.arange(-win, win + 1, dtype=np.float32)
        px = np.floor(uc)[:, None] + offs[None, :]  # [M, O]
        lo = np.maximum(px - 0.5, (uc - hw)[:, None])
        hi = np.minimum(px + 0.5, (uc + hw)[:, None])
        cov = _clamp(hi - lo, 0, 1) * self._grid_fade[rows][rid][:, None]
        ok = (cov > 1.0 / 255) & (px >= 0) & (px < w)
        rr = np.broadcast_to(((rows[rid] + ft) * w)[:, None], px.shape)[ok]
        idx = rr + px[ok].astype(np.intp)
        a = cov[ok][:, None]
        flat = out.reshape(-1).view(_RGB)
        cur = flat[idx].view(np.uint8).reshape(-1, 3)
        flat[idx] = (cur * (1 - a) + _GRID * a + 0.5).astype(np.uint8).view(_RGB).ravel()

    @staticmethod
    def _taper(n: int) -> np.ndarray:
        k = np.arange(n, dtype=np.float32)
        edge = np.minimum(k + 0.5, n - 0.5 - k) / max(0.18 * n, 1.0)
        e = _clamp(edge, 0, 1)
        return e * e * (3 - 2 * e)

    def _draw_shadow(self, out: np.ndarray, i: int, cam: np.ndarray) -> None:
        pos = self.pos[i]
        styles = self._shadow_styles
        if not styles:
            return
        a = pos[[s.parent for s in styles]].copy()
        b = pos[[s.child for s in styles]].copy()
        # The light comes from above, behind and to the left: a point at height y
        # casts its shadow y * (sx, sz) away on the floor.
        for p_ in (a, b):
            hgt_ = np.maximum(p_[:, 1], 0)
            p_[:, 0] += self.shadow_dir[0] * hgt_
            p_[:, 2] += self.shadow_dir[1] * hgt_
        rad = np.array([s.radius for s in styles])
        pulse = float(self.pulse[i])
        since = float(self.since_beat[i])
        ring_r = 0.0
        ring_on = pulse > 0.15 and np.isfinite(since)
        centre = pos[0, [0, 2]]
        if ring_on:
            ring_r = 0.3 * self.sk_height + 0.3 * self.sk_height * min(since / 0.4, 1.0)
        # Floor rectangle to evaluate: the figure's footprint plus margins.
        xz = np.concatenate([a[:, [0, 2]], b[:, [0, 2]]])
        margin = 0.3 * self.sk_height
        lo = np.minimum(xz.min(axis=0) - margin, centre - ring_r - 0.06 * self.sk_height)
        hi = np.maximum(xz.max(axis=0) + margin, centre + ring_r + 0.06 * self.sk_height)
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [lo[0], hi[1]], [hi[0], hi[1]]])
        # Project the floor corners.
        rx = corners[:, 0] - cam[0]
        ry = -cam[1]
        rz = corners[:, 1] - cam[2]
        zc = -ry * self.sin_phi - rz * self.cos_phi
        if np.any(zc < 0.05):
            zc = np.maximum(zc, 0.05)
        yc = ry * self.cos_phi - rz * self.sin_phi
        us = self.cx + self.f * rx / zc
        vs = self.cy - self.f * yc / zc
        step = int(_clamp(self.width // 100, 3, 8))
        x0 = int(max(0, np.floor(us.min())))
        x1 = int(min(self.width, np.ceil(us.max()) + 1))
        y0 = int(max(self.floor_top, np.floor(vs.min())))
        y1 = int(min(self.height, np.ceil(vs.max()) + 1))
        if x1 - x0 < step or y1 - y0 < step:
            return
        nw, nh = (x1 - x0 + step - 1) // step, (y1 - y0 + step - 1) // step
        su = x0 + (np.arange(nw) + 0.5) * step - 0.5
        sv = y0 + (np.arange(nh) + 0.5) * step - 0.5
        t = self._ray_t(sv) * cam[1]
        fz = self._row_z(sv, cam[1]) + cam[2]  # [nh]
        fx = cam[0] + (su[None, :] - self.cx) * (t / self.f)[:, None]  # [nh, nw]
        fzz = np.broadcast_to(fz[:, None], fx.shape)
        # Distance from each sample to each bone's floor projection (float32).
        f32 = np.float32
        ax, az = a[:, 0].astype(f32), a[:, 2].astype(f32)
        ux, uz = (b[:, 0] - a[:, 0]).astype(f32), (b[:, 2] - a[:, 2]).astype(f32)
        hgt = np.maximum((a[:, 1] + b[:, 1]) / 2, 0)
        inv = (1.0 / np.maximum(ux * ux + uz * uz, 1e-8)).astype(f32)
        soft = 0.8 * rad + 0.05 * self.sk_height + 0.32 * hgt
        inv_s2 = (1.0 / (soft * soft)).astype(f32)
        opacity = (1.0 / (1.0 + 2.0 * hgt / self.sk_height)).astype(f32)
        fx32 = fx.astype(f32)[..., None]
        fz32 = fzz.astype(f32)[..., None]
        dx = fx32 - ax
        dz = fz32 - az
        tt = (dx * ux + dz * uz) * inv
        _clamp(tt, 0, 1, out=tt)
        dx -= tt * ux
        dz -= tt * uz
        d2 = dx * dx
        d2 += dz * dz
        d2 *= -inv_s2
        dark = (np.exp(d2) * opacity).max(axis=-1)
        # Contact blob under the root.
        r0 = np.hypot(fx - pos[0, 0], fzz - pos[0, 2]) / (0.3 * self.sk_height)
        dark = np.maximum(dark, 0.4 * np.exp(-r0 * r0))
        # Fade to nothing at the border of the evaluated rectangle.
        dark *= self._taper(nh)[:, None] * self._taper(nw)[None, :]
        keep = 1.0 - 0.7 * _clamp(dark, 0, 1)  # light kept by the shadow, [nh, nw]
        glow = None
        if ring_on:
            rr = np.hypot(fx - centre[0], fzz - centre[1])
            # At least ~1.5 samples wide, so the ring never breaks into dots.
            metres_per_px = float(np.linalg.norm(pos[0] - cam)) / self.f
            width = max(0.035 * self.sk_height, 1.5 * step * metres_per_px)
            glow = 0.8 * pulse * np.exp(-(((rr - ring_r) / width) ** 2))
            keep = keep * (1.0 - glow)
        # Only the samples that change anything are composited.
        touched = keep < 0.99
        if not touched.any():
            return
        rows_t = np.flatnonzero(touched.any(axis=1))
        cols_t = np.flatnonzero(touched.any(axis=0))
        r0, r1 = int(rows_t[0]), int(rows_t[-1]) + 1
        c0, c1 = int(cols_t[0]), int(cols_t[-1]) + 1
        keep = keep[r0:r1, c0:c1]
        if glow is not None:
            glow = glow[r0:r1, c0:c1]
        nh, nw = keep.shape
        y0, x0 = y0 + r0 * step, x0 + c0 * step
        y1, x1 = min(y1, y0 + nh * step), min(x1, x0 + nw * step)
        region = out[y0:y1, x0:x1]
        rh, rw = region.shape[:2]
        full = (nw * step, nh * step)
        a_img = Image.fromarray((keep * 255 + 0.5).astype(np.uint8)).resize(full, Image.BILINEAR)
        res = region.astype(np.uint16)
        res *= np.asarray(a_img)[:rh, :rw, None]
        res >>= 8
        if glow is not None:
            # keep <= 1 - glow, so shadowed floor + ring light stays within 0..255.
            add = (_clamp(glow, 0, 1)[..., None] * _RING + 0.5).astype(np.uint8)
            g_img = Image.fromarray(add, "RGB").resize(full, Image.BILINEAR)
            res += np.asarray(g_img)[:rh, :rw]
        region[:] = res

    def _prepare_bones(self) -> None:
        """Per-bone constant arrays for the vectorised figure pass."""
        st = self.styles
        self._b_par = np.array([s.parent for s in st], np.intp)
        self._b_chi = np.array([s.child for s in st], np.intp)
        self._b_rad = np.array([s.radius for s in st], np.float32)
        self._b_shr = np.array([s.shrink for s in st], np.float32)
        self._b_col = np.array([s.colour for s in st], np.float32).reshape(-1, 3)
        light = np.array([-0.45, -0.65, 0.62], np.float32)
        self._light = light / np.linalg.norm(light)
        half = self._light + np.array([0, 0, 1], np.float32)
        self._half = half / np.linalg.norm(half)
        self._build_lut()
        self._local = threading.local()  # per-thread scratch z-buffer
        self._shadow_styles = [s for s in st if s.shadow]

    _lut_n = 64  # normal quantisation per axis for the shading table

    def _build_lut(self) -> None:
        """Shaded colour of every bone for a grid of screen-space normals.

        Lambert + Blinn specular + rim darkening, light from the upper left front.
        Stored as packed 3-byte RGB items, ``[bone * n * n + iy * n + ix]``.
        """
        q = self._lut_n
        c = (np.arange(q, dtype=np.float32) + 0.5) / (q / 2) - 1.0
        nx, ny = np.meshgrid(c, c)  # [iy, ix]
        r = np.sqrt(nx * nx + ny * ny)
        scale = np.where(r > 1, 1 / np.maximum(r, 1e-6), 1.0)
        nx, ny = nx * scale, ny * scale
        nz = np.sqrt(np.clip(1 - nx * nx - ny * ny, 0, 1))
        L, H = self._light, self._half
        lam = np.clip(nx * L[0] + ny * L[1] + nz * L[2], 0, 1)
        spec = np.clip(nx * H[0] + ny * H[1] + nz * H[2], 0, 1) ** 16
        shade = (0.30 + 0.78 * lam) * (0.55 + 0.45 * nz)
        col = shade[None, ..., None] * self._b_col[:, None, None, :] + (110.0 * spec)[
            None, ..., None]
        lut = (np.clip(col, 0, 255) + 0.5).astype(np.uint8).reshape(-1, 3)
        self._lut = np.ascontiguousarray(lut).view(_RGB).ravel()

    def _draw_figure(self, out: np.ndarray, i: int) -> None:
        """All capsules in one vectorised pass over the union of their bounding boxes.

        Opaque interiors are z-buffered per pixel (np.minimum.at); anti-aliased
        fringes are then blended over whatever is in front of them, bones sorted
        back to front so that the nearest fringe wins where fringes overlap.
        """
        if not len(self.styles):
            return
        h, w = self.height, self.width
        near = 0.05
        pa, pc = self._b_par, self._b_chi
        ax, ay, za = self.u[i, pa], self.v[i, pa], self.z[i, pa]
        bx, by, zb = self.u[i, pc], self.v[i, pc], self.z[i, pc]
        shr = self._b_shr
        if shr.any():
            keep = 1.0 - shr
            mx, my, mz = (ax + bx) / 2, (ay + by) / 2, (za + zb) / 2
            ax, bx = mx + (ax - mx) * keep, mx + (bx - mx) * keep
            ay, by = my + (ay - my) * keep, my + (by - my) * keep
            za, zb = mz + (za - mz) * keep, mz + (zb - mz) * keep
        ok = (za > near) & (zb > near)
        rw = self._b_rad
        ra = self.f * rw / np.maximum(za, near)
        rb = self.f * rw / np.maximum(zb, near)
        rmax = np.maximum(ra, rb) + 1.0
        x0 = _clamp(np.floor(np.minimum(ax, bx) - rmax), 0, w).astype(np.intp)
        x1 = _clamp(np.ceil(np.maximum(ax, bx) + rmax) + 1, 0, w).astype(np.intp)
        y0 = _clamp(np.floor(np.minimum(ay, by) - rmax), 0, h).astype(np.intp)
        y1 = _clamp(np.ceil(np.maximum(ay, by) + rmax) + 1, 0, h).astype(np.intp)
        bw, bh = x1 - x0, y1 - y0
        ok &= (bw > 0) & (bh > 0)
        order = np.argsort(-(za + zb), kind="stable")  # back to front
        order = order[ok[order]]
        if not len(order):
            return
        ux, uy = bx - ax, by - ay
        # Rows of every bone's bounding box, then per row the x-span that the capsule
        # can touch (the centre points within rmax of the row, widened by rmax).
        rcount = bh[order]
        rtot = int(rcount.sum())
        rb_id = np.repeat(order, rcount)
        rstart = np.repeat(np.cumsum(rcount) - rcount, rcount)
        ry = y0[rb_id] + (np.arange(rtot) - rstart)
        yf = ry.astype(np.float32)
        uyr = uy[rb_id]
        ayr = ay[rb_id]
        rr = rmax[rb_id]
        flat_row = np.abs(uyr) < 1e-4
        inv_uy = 1.0 / np.where(flat_row, 1.0, uyr)
        ta = (yf - rr - ayr) * inv_uy
        tb = (yf + rr - ayr) * inv_uy
        t_lo = np.where(flat_row, 0.0, _clamp(np.minimum(ta, tb), 0, 1))
        t_hi = np.where(flat_row, 1.0, _clamp(np.maximum(ta, tb), 0, 1))
        axr, uxr = ax[rb_id], ux[rb_id]
        xa = axr + t_lo * uxr
        xb = axr + t_hi * uxr
        xlo = _clamp(np.floor(np.minimum(xa, xb) - rr), 0, w).astype(np.intp)
        xhi = _clamp(np.ceil(np.maximum(xa, xb) + rr) + 1, 0, w).astype(np.intp)
        span = np.maximum(xhi - xlo, 0)
        total = int(span.sum())
        if not total:
            return
        # Samples are grouped by row and rows by bone, so per-row and per-bone values
        # are spread with np.repeat (a copy) rather than gathered.
        px = np.repeat(xlo - (np.cumsum(span) - span), span) + np.arange(total)
        py = np.repeat(ry, span)
        bid = np.repeat(rb_id, span)
        per_bone = np.add.reduceat(span, np.cumsum(rcount) - rcount)
        inv = 1.0 / np.maximum(ux * ux + uy * uy, 1e-6)
        params = np.stack([ax, ay, ux, uy, inv, ra, rb - ra, za, zb - za, rw]).astype(
            np.float32)[:, order]
        g_ax, g_ay, uxs, uys, g_inv, g_ra, g_dr, g_za, g_dz, g_rw = np.repeat(
            params, per_bone, axis=1)
        # Distance field to the projected segment.
        dx = px.astype(np.float32) - g_ax
        dy = py.astype(np.float32) - g_ay
        t = (dx * uxs + dy * uys) * g_inv
        _clamp(t, 0, 1, out=t)
        ex = dx - t * uxs
        ey = dy - t * uys
        r = g_ra + t * g_dr
        inv_r = 1.0 / r
        nx = ex * inv_r
        ny = ey * inv_r
        rho2 = nx * nx + ny * ny
        cov = r * (1.0 - np.sqrt(rho2)) + 0.5
        _clamp(cov, 0, 1, out=cov)
        sel = np.flatnonzero(cov > 0)
        if not len(sel):
            return
        nx, ny, rho2, cov, t = nx[sel], ny[sel], rho2[sel], cov[sel], t[sel]
        bsel = bid[sel]
        pix = py[sel] * w + px[sel]
        nz = np.sqrt(_clamp(1.0 - rho2, 0, 1))
        zpix = g_za[sel] + t * g_dz[sel] - g_rw[sel] * nz
        # Opaque cores: per-pixel z-buffer; fringes: kept where no nearer core hides them.
        zf = getattr(self._local, "zbuf", None)
        if zf is None:
            zf = np.full(self.width * self.height, np.inf, np.float32)
            self._local.zbuf = zf
        core = cov >= 0.999
        cpix = pix[core]
        np.minimum.at(zf, cpix, zpix[core])
        keep = zpix <= zf[pix]
        keep &= core | (zpix < zf[pix])
        idx = np.flatnonzero(keep)
        nx, ny, cov, bsel, pix = nx[idx], ny[idx], cov[idx], bsel[idx], pix[idx]
        core = core[idx]
        # Lighting from the per-bone table, indexed by the quantised normal.
        q = self._lut_n
        ix = nx * (q / 2) + (q / 2)
        iy = ny * (q / 2) + (q / 2)
        _clamp(ix, 0, q - 1, out=ix)
        _clamp(iy, 0, q - 1, out=iy)
        lut_idx = bsel * (q * q) + iy.astype(np.intp) * q + ix.astype(np.intp)
        col8 = self._lut[lut_idx]  # packed RGB items
        # Pixels as 3-byte items: one fancy index moves a whole RGB triple.
        flat = out.reshape(-1).view(_RGB)
        flat[pix[core]] = col8[core]
        # Fringes are blended after the cores, over whatever is now behind them.
        fr = ~core
        a = cov[fr][:, None]
        fpix = pix[fr]
        behind = flat[fpix].view(np.uint8).reshape(-1, 3)
        front = col8[fr].view(np.uint8).reshape(-1, 3)
        mixed = (behind * (1 - a) + front * a + 0.5).astype(np.uint8)
        flat[fpix] = mixed.view(_RGB).ravel()
        zf[cpix] = np.inf

    def _indicator_layer(self, level: int, down: bool) -> tuple[np.ndarray, np.ndarray]:
        """(1 - alpha, colour * alpha) of the indicator at pulse ``level / 64``, cached."""
        key = (level, down)
        layer = self._ind_cache.get(key)
        if layer is None:
            p = level / 64.0
            on = _DOWNBEAT_ON if down else _BEAT_ON
            r = self._ind_r0 + self._ind_grow * p
            d = self._ind_d
            disc = _clamp(r - d + 0.5, 0, 1)[..., None]
            glow = (0.7 * p * np.exp(-(((d - r) / (0.35 * r)) ** 2)) * (d > r - 1))[..., None]
            col = _BEAT_OFF + (on - _BEAT_OFF) * p
            # disc over the frame, then the glow over that.
            keep = (1 - disc) * (1 - glow)
            add = col * disc * (1 - glow) + on * glow
            layer = (keep.astype(np.float32), add.astype(np.float32))
            self._ind_cache[key] = layer
        return layer

    def _draw_indicator(self, out: np.ndarray, i: int) -> None:
        y0, y1, x0, x1 = self._ind_box
        level = int(round(min(float(self.pulse[i]), 1.0) * 64))
        keep, add = self._indicator_layer(level, bool(self.is_down[i]))
        box = out[y0:y1, x0:x1]
        res = box * keep
        res += add
        res += 0.5
        box[:] = res

    def _draw_timeline(self, out: np.ndarray, i: int) -> None:
        r0, r1 = self._tl_rows
        x0, x1 = self._tl_cols
        if r0 < 0 or r1 > self.height:
            return
        frac = (i + 1) / max(self.n_frames, 1)
        split = int(round(frac * (x1 - x0)))
        out[r0:r1, x0:x0 + split] = self._tl_played[:, :split]
        out[r0:r1, x0 + split:x1] = self._tl_rest[:, split:]
