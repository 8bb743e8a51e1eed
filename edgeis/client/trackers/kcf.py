"""A kernelized correlation filter (KCF; Henriques et al., TPAMI 2015) in numpy.

The installed OpenCV (5.x, without the contrib modules) has no KCF, so this is the published
algorithm on grey-level features: a Gaussian-kernel ridge regression over all cyclic shifts of
a cosine-windowed patch, trained and evaluated in the Fourier domain, with a three-scale search
(as the KCF scale variants do) and linear model interpolation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

Box = tuple[float, float, float, float]  # (cx, cy, w, h) pixels


@dataclass(frozen=True)
class KcfParams:
    """padding: search window = box x (1 + padding); template_px: longest template side (px);
    kernel_sigma: Gaussian kernel width (grey features); output_sigma: label width as a share of
    the box; lam: ridge regulariser; interp: model learning rate; scales: relative scale steps
    tried each frame; scale_penalty: response factor for a scale change."""

    padding: float = 1.5
    template_px: int = 64
    kernel_sigma: float = 0.2
    output_sigma: float = 0.1
    lam: float = 1e-4
    interp: float = 0.075
    scales: tuple[float, ...] = (0.95, 1.0, 1.05)
    scale_penalty: float = 0.97


class KcfTracker:
    """Tracks one box through grey images: ``init`` on the first, ``track`` on each next one."""

    def __init__(self, params: KcfParams | None = None) -> None:
        self.p = params or KcfParams()
        self.box: Box = (0.0, 0.0, 1.0, 1.0)
        self.peak = 0.0  # response peak of the last track (confidence)

    def init(self, gray: np.ndarray, box: Box) -> None:
        """Train on ``gray`` (H, W) uint8 around ``box`` (cx, cy, w, h)."""
        cx, cy, w, h = box
        self.box = (cx, cy, max(w, 4.0), max(h, 4.0))
        win_w, win_h = self.box[2] * (1 + self.p.padding), self.box[3] * (1 + self.p.padding)
        k = self.p.template_px / max(win_w, win_h)
        self._tsize = (max(8, round(win_w * k)) // 2 * 2, max(8, round(win_h * k)) // 2 * 2)
        self._base_window = (win_w, win_h)
        tw, th = self._tsize
        self._cos = np.outer(np.hanning(th), np.hanning(tw)).astype(np.float32)
        sigma = np.sqrt(self.box[2] * self.box[3]) * k * self.p.output_sigma
        ys, xs = np.mgrid[0:th, 0:tw]
        ys = np.where(ys >= th // 2, ys - th, ys)  # label peak at (0, 0), cyclicly
        xs = np.where(xs >= tw // 2, xs - tw, xs)
        self._yf = np.fft.fft2(np.exp(-0.5 * (xs**2 + ys**2) / sigma**2))
        self._scale = 1.0
        x = self._features(gray, cx, cy, 1.0)
        self._xf = np.fft.fft2(x)
        self._alphaf = self._yf / (self._kernel(self._xf, self._xf, x, x) + self.p.lam)
        self._x = x

    def track(self, gray: np.ndarray) -> Box:
        """The box on the next image ``gray``; also updates the model there."""
        cx, cy, _, _ = self.box
        best = None
        for step in self.p.scales:
            scale = self._scale * step
            z = self._features(gray, cx, cy, scale)
            zf = np.fft.fft2(z)
            response = np.real(np.fft.ifft2(self._alphaf * self._kernel(self._xf, zf, self._x, z)))
            peak = float(response.max()) * (1.0 if step == 1.0 else self.p.scale_penalty)
            if best is None or peak > best[0]:
                best = (peak, scale, response)
        assert best is not None
        self.peak, self._scale, response = best
        dy, dx = self._subpixel_peak(response)
        # Pixels per template cell, per axis: the template is not square for a thin box (both
        # sides are rounded to even and at least 8 cells).
        cx += dx * self._base_window[0] * self._scale / self._tsize[0]
        cy += dy * self._base_window[1] * self._scale / self._tsize[1]
        w0, h0 = (
            self._base_window[0] / (1 + self.p.padding),
            self._base_window[1] / (1 + self.p.padding),
        )
        self.box = (cx, cy, w0 * self._scale, h0 * self._scale)
        x = self._features(gray, cx, cy, self._scale)
        xf = np.fft.fft2(x)
        alphaf = self._yf / (self._kernel(xf, xf, x, x) + self.p.lam)
        r = self.p.interp
        self._alphaf = (1 - r) * self._alphaf + r * alphaf
        self._xf = (1 - r) * self._xf + r * xf
        self._x = (1 - r) * self._x + r * x
        return self.box

    @property
    def scale(self) -> float:
        """Box scale relative to the box given to ``init``."""
        return self._scale

    def _features(self, gray: np.ndarray, cx: float, cy: float, scale: float) -> np.ndarray:
        """(th, tw) float32 cosine-windowed grey patch of the window at (cx, cy) x ``scale``."""
        win = (
            max(2, round(self._base_window[0] * scale)),
            max(2, round(self._base_window[1] * scale)),
        )
        patch = cv2.getRectSubPix(gray, win, (float(cx), float(cy)))
        patch = cv2.resize(patch, self._tsize, interpolation=cv2.INTER_AREA)
        return (patch.astype(np.float32) / 255.0 - 0.5) * self._cos

    def _kernel(self, xf: np.ndarray, zf: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """FFT of the Gaussian kernel correlation of x and z (all cyclic shifts at once)."""
        n = x.size
        cross = np.real(np.fft.ifft2(np.conj(xf) * zf))
        d = np.maximum(0.0, (np.sum(x * x) + np.sum(z * z) - 2.0 * cross) / n)
        return np.fft.fft2(np.exp(-d / self.p.kernel_sigma**2))

    @staticmethod
    def _subpixel_peak(response: np.ndarray) -> tuple[float, float]:
        """(dy, dx) cyclic shift of the response peak, refined by a parabola on each axis."""
        th, tw = response.shape
        py, px = np.unravel_index(int(np.argmax(response)), response.shape)

        def refine(left: float, mid: float, right: float) -> float:
            den = left - 2 * mid + right
            return 0.0 if abs(den) < 1e-12 else 0.5 * (left - right) / den

        dy = py + refine(response[(py - 1) % th, px], response[py, px], response[(py + 1) % th, px])
        dx = px + refine(response[py, (px - 1) % tw], response[py, px], response[py, (px + 1) % tw])
        dy = dy - th if dy > th / 2 else dy
        dx = dx - tw if dx > tw / 2 else dx
        return float(dy), float(dx)
