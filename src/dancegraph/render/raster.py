"""The dance video's scene: everything drawn around the figure, frame by frame.

The scene is drawn with numpy only, frame by frame, into a ``uint8`` RGB buffer:

* a static sky/floor gradient with distance fog (computed once);
* an anti-aliased floor grid. The camera (:mod:`.camera`) keeps a fixed orientation
  (it only translates to follow the dancer), so every floor row has a fixed distance:
  lines of constant z are exact per-row box-filter coverages, lines of constant x are
  a few pixels per row per line;
* a soft shadow: each bone projected straight down onto the floor as a blurred
  capsule whose penumbra widens and fades with the bone's height, evaluated at a
  reduced resolution over the shadow's screen rectangle and upsampled;
* an expanding light ring on the floor under the dancer on every beat;
* the figure: shaded capsules (:mod:`.figure`, styled by :mod:`.styles`);
* a beat indicator (a glowing disc in the top-right corner that flashes and swells on
  every beat) and a timeline strip with the beats marked;
* the song's section label (``A``, ``B``, ...) in the top-left corner, when sections are
  given: each label is drawn once with PIL's default font into a cached layer, so a
  frame only blends one small box.

All geometry of the whole clip (forward kinematics, camera path, projections) is
computed up front, vectorised over frames; the per-frame loop only rasterises.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ..motion.kinematics import forward_kinematics
from ..motion.skeleton import Motion
from .camera import Camera
from .figure import RGB as _RGB
from .figure import Figure
from .figure import clamp as _clamp
from .styles import BoneStyle, bone_styles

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
    sections : sequence, optional
        The song's sections, each ``(start, end, label)`` in seconds or a mapping with
        those keys (``report.json``'s ``structure.sections``): the label of the section
        playing is shown in the top-left corner.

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
                 strength: np.ndarray | None = None, sections=None) -> None:
        self.width, self.height = int(size[0]), int(size[1])
        w, h = self.width, self.height
        self.fps = motion.fps
        self.n_frames = motion.n_frames
        self.styles = bone_styles(motion.skeleton)
        self._shadow_styles = [s for s in self.styles if s.shadow]
        sk_height = motion.skeleton.height() or 1.75
        self.sk_height = sk_height

        pos = forward_kinematics(motion)  # [F, J, 3]
        # The floor is y = 0. A file whose feet are far from it (a BVH in another
        # convention) is shifted so that its usual lowest point touches the floor.
        lowest = float(np.percentile(pos[..., 1].min(axis=1), 5)) if len(pos) else 0.0
        if abs(lowest) > 0.1 * sk_height:
            pos = pos - np.array([0.0, lowest, 0.0])
        self.floor_shift = lowest if abs(lowest) > 0.1 * sk_height else 0.0
        self.pos = pos

        # -- camera: fixed orientation, follows the root's floor position smoothly.
        camera = Camera.following(pos, motion.fps, (w, h), sk_height, fov_deg=self.fov_deg,
                                  pitch_deg=self.pitch_deg)
        self.camera = camera
        self.cam = camera.path  # [F, 3]
        self.f, self.cx, self.cy = camera.f, camera.cx, camera.cy
        self.sin_phi, self.cos_phi = camera.sin_phi, camera.cos_phi
        self.u, self.v, self.z = camera.project(pos)  # all joints of all frames
        self.figure = Figure(self.styles, (w, h), camera.f)

        # -- floor geometry per screen row (fixed because the camera does not rotate).
        self.horizon = camera.horizon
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
        self._build_labels(sections or (), t)

    # --------------------------------------------------------------- static parts
    def _build_labels(self, sections, t: np.ndarray) -> None:
        """Per frame the index of its section's label layer (-1: none), and the layers."""
        spans = []
        for sec in sections:
            if isinstance(sec, dict):
                a, b, lab = sec["start"], sec["end"], sec["label"]
            else:
                a, b, lab = sec[0], sec[1], sec[2]
            spans.append((float(a), float(b), str(lab)))
        self.label_of = np.full(self.n_frames, -1, np.int32)
        self._labels: list[tuple[np.ndarray, np.ndarray]] = []
        if not spans:
            return
        h, w = self.height, self.width
        size = max(10, int(round(0.045 * h)))
        try:
            font = ImageFont.load_default(size=size)
        except TypeError:                      # Pillow < 10.1: one bitmap size
            font = ImageFont.load_default()
        names = sorted({lab for _, _, lab in spans})
        pad = max(2, size // 4)
        x0, y0 = int(0.03 * w), int(0.03 * h)
        for lab in names:
            text = f"section {lab}"
            box = ImageDraw.Draw(Image.new("L", (1, 1))).textbbox((0, 0), text, font=font)
            tw, th = box[2] - box[0] + 2 * pad, box[3] - box[1] + 2 * pad
            tw, th = min(tw, w - x0), min(th, h - y0)
            mask = Image.new("L", (max(tw, 1), max(th, 1)), 0)
            ImageDraw.Draw(mask).text((pad - box[0], pad - box[1]), text, fill=255, font=font)
            alpha = np.asarray(mask, np.float32)[..., None] / 255.0
            # a dark plate at 45% under white text
            plate = 0.45
            keep = (1 - plate) * (1 - alpha)
            add = alpha * 240.0
            self._labels.append((keep.astype(np.float32), add.astype(np.float32)))
        self._label_xy = (x0, y0)
        index = {lab: k for k, lab in enumerate(names)}
        for a, b, lab in spans:
            self.label_of[(t >= a - 1e-9) & (t < b - 1e-9)] = index[lab]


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
            d = self.camera.row_dist(rows[ft:], cam_y)
            fog = _clamp((d - 2.0) / (self.fog_far - 2.0), 0, 1)[:, None] ** 0.7
            bg[ft:] = _FLOOR_NEAR * (1 - fog) + _FLOOR_FAR * fog
            # grid visibility per row: full up close, gone at fog_far.
            self._grid_fade = _clamp((self.fog_far - d) / (self.fog_far - self.fog_near),
                                      0, 1).astype(np.float32)
            # z-range of each row (for exact box-filter coverage of z-lines).
            self._row_zlo = self.camera.row_z(rows[ft:] - 0.5, cam_y)
            self._row_zhi = self.camera.row_z(rows[ft:] + 0.5, cam_y)
            # metres per pixel across each row.
            self._row_scale = self.camera.ray_t(rows[ft:]) * cam_y / self.f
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
        self.figure.draw(out, self.u[i], self.v[i], self.z[i])
        self._draw_indicator(out, i)
        self._draw_timeline(out, i)
        if self._labels and self.label_of[i] >= 0:
            self._draw_label(out, int(self.label_of[i]))
        return out

    def _draw_label(self, out: np.ndarray, k: int) -> None:
        keep, add = self._labels[k]
        x0, y0 = self._label_xy
        box = out[y0:y0 + keep.shape[0], x0:x0 + keep.shape[1]]
        res = box * keep[:box.shape[0], :box.shape[1]]
        res += add[:box.shape[0], :box.shape[1]]
        res += 0.5
        box[:] = res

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
        t = self.camera.ray_t(sv) * cam[1]
        fz = self.camera.row_z(sv, cam[1]) + cam[2]  # [nh]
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
