"""``random``: seeded uniformly random pixel order, nearest-neighbour fill; the floor every sampler must beat."""

from __future__ import annotations

import numpy as np

from .protocol import Sampler
from .reconstruct import nearest_fill

__all__ = ["RandomSampler"]


class RandomSampler(Sampler):
    """Evaluate pixels in a seeded uniformly random order; fill the rest from the nearest evaluated pixel.

    A random permutation of all pixels is drawn once at bind time, so any
    budget is a prefix of one order and counts are monotone by construction.
    """

    name = "random"
    params: dict = {}

    def _setup(self):
        n = self.oracle.n_pixels
        self._order = self.rng.permutation(n)
        self._pos = 0
        self._rows = np.empty(0, np.intp)
        self._cols = np.empty(0, np.intp)
        self._vals = np.empty((0, 3), np.float32)
        self._chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def _step(self, max_evals):
        rows, cols = self._next_in_order(self._order, self._pos, max_evals)
        if rows.size:
            rgb, _ = self.oracle.evaluate(rows, cols)
            self._chunks.append((rows, cols, rgb))
            self._pos += rows.size
        self.finished = self._pos >= self._order.size

    def _gather(self):
        if self._chunks:
            rows, cols, vals = zip(*self._chunks)
            self._rows = np.concatenate([self._rows, *rows])
            self._cols = np.concatenate([self._cols, *cols])
            self._vals = np.concatenate([self._vals, *vals])
            self._chunks.clear()
        return self._rows, self._cols, self._vals

    def _reconstruct(self):
        rows, cols, vals = self._gather()
        if rows.size == 0:
            return np.zeros(self.shape + (3,), np.float32)
        if rows.size == self.oracle.n_pixels:
            out = np.empty(self.shape + (3,), np.float32)
            out[rows, cols] = vals
            return out
        return nearest_fill(rows, cols, vals, self.shape)
