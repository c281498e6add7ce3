"""Fixed-shape batches: a jitted function compiles once whatever the number of rows."""

from __future__ import annotations

import numpy as np


def in_batches(fn, X, batch: int) -> list[np.ndarray]:
    """Apply a vectorised `fn` (rows -> an array or a tuple of arrays, one value per row) to
    the rows of `X` in chunks of exactly `batch` rows (the last padded by repeating its last
    row); returns one (len(X),) array per output of `fn`."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    outs = None
    for s in range(0, X.shape[0], batch):
        chunk = X[s:s + batch]
        k = chunk.shape[0]
        if k < batch:
            chunk = np.concatenate([chunk, np.repeat(chunk[-1:], batch - k, axis=0)])
        res = fn(chunk)
        res = res if isinstance(res, tuple) else (res,)
        if outs is None:
            outs = [np.empty(X.shape[0]) for _ in res]
        for o, r in zip(outs, res):
            o[s:s + k] = np.asarray(r)[:k]
    return outs
