"""One GTSAM factor a GPS fix, with the lever arm and the GPS time offset as graph variables.

A fix at LiDAR-clock time ``t = t_gps + time_offset_s + dt`` measures the antenna
``p(t) = sum_i w_i(t) (t_i + R_i l)``: the antenna positions of the (up to) four keyframes
around ``t``, combined with cubic Lagrange weights over their times. Linear interpolation
between decimated keyframes 1.2 s apart would miss a turn's arc by centimetres (the chord's
sagitta); the cubic's error there is a tenth of a millimetre. Every fix is its own factor, so
5 Hz fixes between keyframes 1.2 s apart all count (``GpsAttachment`` keeps one value a
keyframe); float and single fixes, whose errors wander slowly, stay one value a keyframe
(a factor of the same form on that keyframe alone). ``l`` (the lever arm, Vector3) and ``dt`` (a correction to the configured time
offset, Vector1) are variables with priors at the configured values when estimated, constants
otherwise. GTSAM has no such factor, hence a ``gtsam.CustomFactor`` with analytic Jacobians.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from sitemap.registration.gps import FIXED, GpsAttachment, GpsMeasurements


def L() -> int:
    return gtsam.symbol("l", 0)


def D() -> int:
    return gtsam.symbol("d", 0)


@dataclass
class FixStencil:
    """A fix and the keyframes its antenna position is interpolated from."""

    fix: int
    """Index into GpsMeasurements."""
    nodes: np.ndarray
    """Keyframe indices (2-4, increasing)."""


def stencils(meas: GpsMeasurements, active: np.ndarray, kf_times: np.ndarray) -> list[FixStencil]:
    """The active fixed-RTK fixes inside the keyframes' span, each with up to two keyframes on either side.

    Only fixed RTK: its errors are close to independent from epoch to epoch, so every fix adds
    information. A float or single solution wanders slowly (its error is correlated over
    seconds): five of them a second say little more than one, and as separate factors they
    would pull the trajectory along their wander. They stay one factor a keyframe
    (``float_attachments``).
    """
    out = []
    K = len(kf_times)
    if K < 2:
        return out
    for i in np.flatnonzero(active & (meas.fix == FIXED)):
        t = meas.time[i]
        if t < kf_times[0] or t > kf_times[-1]:
            continue
        j = int(np.clip(np.searchsorted(kf_times, t, side="right") - 1, 0, K - 2))
        out.append(FixStencil(int(i), np.arange(max(j - 1, 0), min(j + 3, K))))
    return out


def float_attachments(meas: GpsMeasurements, attachments: list[GpsAttachment]) -> list[GpsAttachment]:
    """The keyframe attachments that interpolate a float or single fix (see ``stencils``)."""
    return [a for a in attachments if meas.fix[a.fixes[0]] != FIXED or meas.fix[a.fixes[1]] != FIXED]


def lagrange(t: float, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lagrange weights of ``nodes`` at ``t`` and their derivatives d w / d t."""
    n = len(nodes)
    w = np.ones(n)
    dw = np.zeros(n)
    for i in range(n):
        others = [j for j in range(n) if j != i]
        den = np.prod([nodes[i] - nodes[j] for j in others])
        terms = [t - nodes[j] for j in others]
        w[i] = np.prod(terms) / den
        dw[i] = sum(np.prod([terms[m] for m in range(len(terms)) if m != k]) for k in range(len(terms))) / den
    return w, dw


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def fix_factor(
    keys: list[int],
    node_times: np.ndarray,
    t_fix: float,
    enu: np.ndarray,
    noise: gtsam.noiseModel.Base,
    lever_arm: np.ndarray,
    estimate_lever: bool,
    estimate_offset: bool,
) -> gtsam.CustomFactor:
    """The factor on the keyframe poses ``keys`` (+ ``L()``, ``D()`` when estimated)."""
    n = len(keys)
    z = np.asarray(enu, dtype=np.float64)
    l0 = np.asarray(lever_arm, dtype=np.float64)
    w0, dw0 = lagrange(t_fix, node_times)
    all_keys = list(keys) + ([L()] if estimate_lever else []) + ([D()] if estimate_offset else [])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        lev = values.atVector(L()) if estimate_lever else l0
        if estimate_offset:
            w, dw = lagrange(t_fix + float(values.atVector(D())[0]), node_times)
        else:
            w, dw = w0, dw0
        Ts = [values.atPose3(k) for k in keys]
        Rs = [T.rotation().matrix() for T in Ts]
        ps = [T.translation() + R @ lev for T, R in zip(Ts, Rs)]
        r = sum(wi * p for wi, p in zip(w, ps)) - z
        if H is not None:
            S = _skew(lev)
            for i in range(n):  # Pose3 tangent (omega, v): dt = R v, d(R l) = -R [l]x omega
                H[i] = w[i] * np.hstack([-Rs[i] @ S, Rs[i]])
            m = n
            if estimate_lever:
                H[m] = sum(wi * R for wi, R in zip(w, Rs))
                m += 1
            if estimate_offset:
                H[m] = sum(d * p for d, p in zip(dw, ps)).reshape(3, 1)
        return r

    return gtsam.CustomFactor(noise, all_keys, error)
