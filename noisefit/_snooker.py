"""The differential-evolution snooker move (ter Braak & Vrugt 2008), for emcee.

emcee 3.1.6's ``DESnookerMove`` does not leave its target invariant: it projects on
``u = (x - z) / sqrt(|x - z|)`` instead of the unit vector, so the step grows with the
distance to the anchor ``z``, and it raises the distance ratio to ``(d - 1) / 2`` instead of
``d - 1``. On a product of four log-gamma(2) densities (variance psi'(2) = 0.645) it gives
variance 0.40, and 0.57 (sd 6% narrow) when it is mixed 20% with ``DEMove`` as
:func:`noisefit.bayes.sample_posterior` does. Replacing it raised the pooled 90% coverage of
the matched AVAR posteriors from 0.87-0.88 to 0.88-0.91 (benchmarks/README.md,
calibration_avar.py); tests/test_bayes.py checks this move against that closed form.

The move, for walker ``x`` and three walkers ``z, z1, z2`` of the complementary ensemble:
``e = (x - z) / |x - z|``, ``x' = x + gamma (e . (z1 - z2)) e``, accepted with probability
``min(1, pi(x') |x' - z|^(d-1) / (pi(x) |x - z|^(d-1)))`` (ter Braak & Vrugt 2008, eq. 4;
gamma = 1.7 is their default).
"""

from __future__ import annotations

import numpy as np
from emcee.moves import RedBlueMove


class SnookerMove(RedBlueMove):
    """DE snooker update with the Hastings factor ``(d - 1) log(|x' - z| / |x - z|)``."""

    def __init__(self, gamma: float = 1.7):
        self.gamma = float(gamma)
        super().__init__(nsplits=4)

    def get_proposal(self, s, c, random):
        ns, d = s.shape
        # one walker from each of three other sub-ensembles (distinct by construction),
        # in random roles
        pts = np.stack([c[j][random.randint(len(c[j]), size=ns)] for j in range(3)], axis=1)
        order = np.argsort(random.rand(ns, 3), axis=1)
        pts = np.take_along_axis(pts, order[:, :, None], axis=1)
        z, z1, z2 = pts[:, 0], pts[:, 1], pts[:, 2]
        r = np.linalg.norm(s - z, axis=1)
        ok = r > 0                              # a walker on its anchor stays put
        e = (s - z) / np.where(ok, r, 1.0)[:, None]
        q = s + (self.gamma * np.einsum("ij,ij->i", e, z1 - z2))[:, None] * e
        with np.errstate(divide="ignore"):
            log_ratio = np.log(np.linalg.norm(q - z, axis=1)) - np.log(np.where(ok, r, 1.0))
        return q, np.where(ok, (d - 1.0) * log_ratio, 0.0)
