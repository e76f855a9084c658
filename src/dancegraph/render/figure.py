"""The rasteriser core: the figure as shaded capsules, z-buffered and anti-aliased.

Each bone is a screen-space impostor: the distance field to its projected segment,
a per-pixel sphere-like normal shaded from a per-bone table (Lambert and Blinn
lighting, a rim term), an anti-aliased edge; bones are drawn back to front
(painter's algorithm by mean depth) *and* z-tested per pixel, so crossing limbs
occlude correctly. Also the two helpers the rest of the rasteriser shares:
:func:`clamp` and the packed-pixel dtype :data:`RGB`.
"""

from __future__ import annotations

import threading

import numpy as np

from .styles import BoneStyle

__all__ = ["Figure"]

RGB = np.dtype("V3")
"""One packed RGB pixel: one fancy index moves a whole triple."""


def clamp(a, lo, hi, out=None):
    """``np.clip`` without its Python-level overhead (two ufunc calls)."""
    r = np.maximum(a, lo, out=out)
    if isinstance(r, np.ndarray):
        return np.minimum(r, hi, out=r)
    return np.minimum(r, hi)


class Figure:
    """The capsules of one skeleton, ready to be drawn frame after frame.

    Parameters
    ----------
    styles : list of BoneStyle
        The bones to draw (:func:`dancegraph.render.styles.bone_styles`).
    size : (int, int)
        Frame width and height in pixels.
    f : float
        The camera's focal length in pixels.
    """

    lut_n = 64  # normal quantisation per axis for the shading table

    def __init__(self, styles: list[BoneStyle], size: tuple[int, int], f: float) -> None:
        self.styles = list(styles)
        self.width, self.height = int(size[0]), int(size[1])
        self.f = f
        # Per-bone constant arrays for the vectorised pass.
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

    def _build_lut(self) -> None:
        """Shaded colour of every bone for a grid of screen-space normals.

        Lambert + Blinn specular + rim darkening, light from the upper left front.
        Stored as packed 3-byte RGB items, ``[bone * n * n + iy * n + ix]``.
        """
        q = self.lut_n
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
        self._lut = np.ascontiguousarray(lut).view(RGB).ravel()

    def draw(self, out: np.ndarray, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> None:
        """Draw all capsules into ``out`` in one vectorised pass over their bounding boxes.

        ``u``, ``v`` (pixels) and ``z`` (depth in metres) are the projected joints of one
        frame, ``[J]`` float32 each; ``out`` is an ``[H, W, 3]`` uint8 frame.

        Opaque interiors are z-buffered per pixel (np.minimum.at); anti-aliased
        fringes are then blended over whatever is in front of them, bones sorted
        back to front so that the nearest fringe wins where fringes overlap.
        """
        if not len(self.styles):
            return
        h, w = self.height, self.width
        near = 0.05
        pa, pc = self._b_par, self._b_chi
        ax, ay, za = u[pa], v[pa], z[pa]
        bx, by, zb = u[pc], v[pc], z[pc]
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
        x0 = clamp(np.floor(np.minimum(ax, bx) - rmax), 0, w).astype(np.intp)
        x1 = clamp(np.ceil(np.maximum(ax, bx) + rmax) + 1, 0, w).astype(np.intp)
        y0 = clamp(np.floor(np.minimum(ay, by) - rmax), 0, h).astype(np.intp)
        y1 = clamp(np.ceil(np.maximum(ay, by) + rmax) + 1, 0, h).astype(np.intp)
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
        t_lo = np.where(flat_row, 0.0, clamp(np.minimum(ta, tb), 0, 1))
        t_hi = np.where(flat_row, 1.0, clamp(np.maximum(ta, tb), 0, 1))
        axr, uxr = ax[rb_id], ux[rb_id]
        xa = axr + t_lo * uxr
        xb = axr + t_hi * uxr
        xlo = clamp(np.floor(np.minimum(xa, xb) - rr), 0, w).astype(np.intp)
        xhi = clamp(np.ceil(np.maximum(xa, xb) + rr) + 1, 0, w).astype(np.intp)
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
        clamp(t, 0, 1, out=t)
        ex = dx - t * uxs
        ey = dy - t * uys
        r = g_ra + t * g_dr
        inv_r = 1.0 / r
        nx = ex * inv_r
        ny = ey * inv_r
        rho2 = nx * nx + ny * ny
        cov = r * (1.0 - np.sqrt(rho2)) + 0.5
        clamp(cov, 0, 1, out=cov)
        sel = np.flatnonzero(cov > 0)
        if not len(sel):
            return
        nx, ny, rho2, cov, t = nx[sel], ny[sel], rho2[sel], cov[sel], t[sel]
        bsel = bid[sel]
        pix = py[sel] * w + px[sel]
        nz = np.sqrt(clamp(1.0 - rho2, 0, 1))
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
        q = self.lut_n
        ix = nx * (q / 2) + (q / 2)
        iy = ny * (q / 2) + (q / 2)
        clamp(ix, 0, q - 1, out=ix)
        clamp(iy, 0, q - 1, out=iy)
        lut_idx = bsel * (q * q) + iy.astype(np.intp) * q + ix.astype(np.intp)
        col8 = self._lut[lut_idx]  # packed RGB items
        # Pixels as 3-byte items: one fancy index moves a whole RGB triple.
        flat = out.reshape(-1).view(RGB)
        flat[pix[core]] = col8[core]
        # Fringes are blended after the cores, over whatever is now behind them.
        fr = ~core
        a = cov[fr][:, None]
        fpix = pix[fr]
        behind = flat[fpix].view(np.uint8).reshape(-1, 3)
        front = col8[fr].view(np.uint8).reshape(-1, 3)
        mixed = (behind * (1 - a) + front * a + 0.5).astype(np.uint8)
        flat[fpix] = mixed.view(RGB).ravel()
        zf[cpix] = np.inf
