"""Metric lifting of estimated hands: the paper's two-stage camera-space optimisation (pure numpy).

Input per hand-frame ``n`` (all frames and hands of a clip flattened into one batch):
21 image keypoints in pixels, per-keypoint confidences, 21 hand-relative 3-D joints from the
estimator (camera-aligned axes, any scale and origin) and the person's hand length in metres.

1. Scale: the relative joints are rescaled so that their bone chain wrist -> middle MCP -> PIP
   -> DIP -> tip (:func:`skelpipe.skeleton.hand_length`) equals the hand length, and re-centred
   on the wrist: the template ``Q`` (N, 21, 3) metres.
2. Stage 1, translation only (the estimator's rotation fixed): a closed-form, confidence-
   weighted linear least-squares start (``t_x - x_i t_z = x_i Q_iz - Q_ix`` and the same in y,
   for normalised rays ``(x_i, y_i)``), then Gauss-Newton on the robust (Huber) reprojection error.
3. Stage 2, rotation and translation: ``X_i = R Q_i + t`` with ``R`` an axis-angle correction
   about the wrist, refined by robust Gauss-Newton with a weak prior toward the estimator's
   rotation (``R = I``) and an optional smoothness prior on the wrist's acceleration along each
   hand track. Without smoothness the normal equations are (N, 6, 6) batched solves; with it
   they are one block-banded system (a banded Cholesky solve), never a per-frame Python loop.

Residuals are in undistorted pixels (``f * normalised ray``); the reported RMSE is measured with
the full distortion model against the observed pixels.

scipy is imported where it is first used: lift-human fits after the last frame is estimated, and
importing scipy's linalg / spatial / optimize up front delayed the stage's first frame by ~0.4 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Intrinsics, project_points
from ..skeleton import NUM_KEYPOINTS, hand_length

MIN_DEPTH_M = 0.02  # points closer than this to the camera plane are clamped inside the solver
JACOBIAN_CHUNK = 1024  # hand-frames whose (21, 2, 6) Jacobians exist at once (2 kB each)


@dataclass(frozen=True)
class LiftSettings:
    """Solver settings. Units: pixels (px), metres (m), radians (rad), frames."""

    pixel_sigma_px: float = 1.0
    huber_px: float = 3.0                 # robust loss threshold on a keypoint's 2-D residual
    rotation_prior_rad: float = 0.2       # std of the prior toward the estimator's rotation
    smoothness_m: float | None = 0.01     # std of the wrist acceleration per frame^2; None = off
    stage1_iterations: int = 6
    stage2_iterations: int = 10
    min_keypoints: int = 6                # fewer confident keypoints -> the hand-frame is not lifted
    min_confidence: float = 0.05

    def __post_init__(self) -> None:
        if self.pixel_sigma_px <= 0 or self.huber_px <= 0 or self.rotation_prior_rad <= 0:
            raise ValueError("pixel_sigma_px, huber_px and rotation_prior_rad must be positive")
        if self.smoothness_m is not None and self.smoothness_m <= 0:
            raise ValueError("smoothness_m must be positive or None")


@dataclass(frozen=True)
class HandObservations:
    """A batch of N detected hand-frames.

    pixels: (N, 21, 2) px in the (distorted) image. confidence: (N, 21) in [0, 1].
    joints_rel: (N, 21, 3) estimator joints, camera-aligned axes, any scale/origin.
    hand_size_m: (N,) metres. track: (N,) int hand-track id; frame: (N,) int frame index
    (smoothness couples consecutive frames of one track only).
    """

    pixels: np.ndarray
    confidence: np.ndarray
    joints_rel: np.ndarray
    hand_size_m: np.ndarray
    track: np.ndarray
    frame: np.ndarray

    @staticmethod
    def single_frames(pixels: np.ndarray, joints_rel: np.ndarray, hand_size_m: float | np.ndarray,
                      confidence: np.ndarray | None = None) -> HandObservations:
        """Independent hand-frames (no temporal coupling): every one its own track."""
        pixels = np.asarray(pixels, dtype=np.float64)
        n = len(pixels)
        conf = np.ones(pixels.shape[:2]) if confidence is None else np.asarray(confidence, np.float64)
        return HandObservations(pixels, conf, np.asarray(joints_rel, dtype=np.float64),
                                np.broadcast_to(np.asarray(hand_size_m, np.float64), (n,)).copy(),
                                np.arange(n), np.zeros(n, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.pixels)


@dataclass(frozen=True)
class LiftResult:
    """Per hand-frame outputs, N of each.

    points_cam: (N, 21, 3) metres, camera frame (stage 2). stage1_points_cam: the stage-1 fit.
    rmse_px: (N,) reprojection RMSE per coordinate, px. scale: (N,) metres per estimator unit.
    rotation_correction_rad: (N,) angle of the stage-2 correction. ok: (N,) bool, lifted.
    """

    points_cam: np.ndarray
    stage1_points_cam: np.ndarray
    rmse_px: np.ndarray
    stage1_rmse_px: np.ndarray
    scale: np.ndarray
    rotation_correction_rad: np.ndarray
    ok: np.ndarray


def scaled_template(joints_rel: np.ndarray, hand_size_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wrist-centred joints rescaled to the hand length.

    joints_rel: (N, 21, 3) any unit; hand_size_m: (N,) metres -> ((N, 21, 3) metres, (N,) scale).
    """
    joints_rel = np.asarray(joints_rel, dtype=np.float64)
    length = hand_length(joints_rel)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(length > 0, np.asarray(hand_size_m, np.float64) / length, np.nan)
    template = (joints_rel - joints_rel[:, :1]) * scale[:, None, None]
    return template, scale


def normalised_rays(pixels: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(N, 21, 2) distorted pixels -> (N, 21, 2) undistorted normalised image coordinates."""
    pixels = np.asarray(pixels, dtype=np.float64)
    flat = pixels.reshape(-1, 2)
    if intr.dist:
        import cv2

        norm = cv2.undistortPoints(flat.reshape(-1, 1, 2), intr.K, intr.dist_array, None, None,
                                   criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10))
        norm = norm.reshape(-1, 2)
    else:
        norm = np.stack([(flat[:, 0] - intr.cx) / intr.fx, (flat[:, 1] - intr.cy) / intr.fy], axis=-1)
    return norm.reshape(pixels.shape)


def lift_hands(obs: HandObservations, intr: Intrinsics,
               settings: LiftSettings = LiftSettings()) -> LiftResult:
    """Two-stage metric fit of every hand-frame in ``obs`` (see the module docstring)."""
    n = len(obs)
    focal = np.array([intr.fx, intr.fy])
    template, scale = scaled_template(obs.joints_rel, obs.hand_size_m)
    conf = np.where(np.isfinite(obs.pixels).all(-1), np.clip(obs.confidence, 0.0, 1.0), 0.0)
    conf = np.where(conf >= settings.min_confidence, conf, 0.0)
    ok = ((conf > 0).sum(-1) >= settings.min_keypoints) & np.isfinite(scale) & (scale > 0)
    template = np.where(ok[:, None, None], template, 0.0)
    conf = np.where(ok[:, None], conf, 0.0)
    # observations in "ideal pixels": f * undistorted normalised ray (px)
    rays = normalised_rays(np.where(np.isfinite(obs.pixels), obs.pixels, 0.0), intr)
    target = rays * focal

    t = _linear_translation(template, rays, conf, focal)
    ok &= np.isfinite(t).all(-1) & (t[:, 2] > MIN_DEPTH_M)
    t = np.where(ok[:, None], t, np.array([0.0, 0.0, 1.0]))
    conf = np.where(ok[:, None], conf, 0.0)
    problem = _Problem(template, target, conf, focal, settings)

    # stage 1: robust refinement of the translation, rotation fixed
    fit = problem.evaluate(None, t)
    for _ in range(settings.stage1_iterations):
        fit = _translation_step(problem, fit)
    stage1 = fit.points

    # stage 2: rotation (axis-angle about the wrist) and translation, jointly
    fit = problem.evaluate(np.zeros((n, 3)), fit.t)
    smooth = _Smoothness.build(obs, ok, settings.smoothness_m)
    for _ in range(settings.stage2_iterations):
        fit = _pose_step(problem, fit, smooth)
    points, rotvec = fit.points, fit.rotvec

    nan = np.full((NUM_KEYPOINTS, 3), np.nan)
    points = np.where(ok[:, None, None], points, nan)
    stage1 = np.where(ok[:, None, None], stage1, nan)
    return LiftResult(points_cam=points, stage1_points_cam=stage1,
                      rmse_px=reprojection_rmse(points, obs.pixels, conf, intr),
                      stage1_rmse_px=reprojection_rmse(stage1, obs.pixels, conf, intr),
                      scale=np.where(ok, scale, np.nan),
                      rotation_correction_rad=np.where(ok, np.linalg.norm(rotvec, axis=-1), np.nan),
                      ok=ok)


def reprojection_rmse(points_cam: np.ndarray, pixels: np.ndarray, confidence: np.ndarray,
                      intr: Intrinsics) -> np.ndarray:
    """Per hand-frame RMSE per coordinate (px) over keypoints with confidence > 0 -> (N,)."""
    n = len(points_cam)
    if n == 0:
        return np.zeros(0)
    proj = project_points(points_cam.reshape(-1, 3), intr)[:, :2].reshape(n, NUM_KEYPOINTS, 2)
    used = (confidence > 0) & np.isfinite(proj).all(-1) & np.isfinite(pixels).all(-1)
    sq = np.where(used[..., None], (np.nan_to_num(proj) - np.nan_to_num(pixels)) ** 2, 0.0).sum((-1, -2))
    count = 2 * used.sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(count > 0, np.sqrt(sq / np.maximum(count, 1)), np.nan)


# ---- solver pieces (all batched over N) -------------------------------------------------------

def _rotate(template: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """Rotate (N, 21, 3) points by (N, 3) axis-angle vectors about the origin (the wrist)."""
    if len(template) == 0:
        return template.copy()
    from scipy.spatial.transform import Rotation  # scipy on first use (see the module docstring)

    mats = Rotation.from_rotvec(rotvec).as_matrix()  # (N, 3, 3)
    return template @ np.swapaxes(mats, 1, 2)


def _linear_translation(template: np.ndarray, rays: np.ndarray, conf: np.ndarray,
                        focal: np.ndarray) -> np.ndarray:
    """Closed-form weighted LS for the wrist translation. Returns (N, 3) metres (NaN if singular)."""
    n = len(template)
    x, y = rays[..., 0], rays[..., 1]
    qx, qy, qz = template[..., 0], template[..., 1], template[..., 2]
    zeros, ones = np.zeros_like(x), np.ones_like(x)
    # rows scaled by the focal so both equations weigh like pixels x depth
    ax = np.stack([ones, zeros, -x], axis=-1) * focal[0]
    ay = np.stack([zeros, ones, -y], axis=-1) * focal[1]
    a = np.concatenate([ax, ay], axis=1)                                 # (N, 42, 3)
    b = np.concatenate([(x * qz - qx) * focal[0], (y * qz - qy) * focal[1]], axis=1)  # (N, 42)
    w = np.concatenate([conf, conf], axis=1)                             # (N, 42)
    wa = a * w[..., None]
    ata = np.swapaxes(wa, 1, 2) @ a                                      # (N, 3, 3)
    atb = (np.swapaxes(wa, 1, 2) @ b[..., None])[..., 0]                 # (N, 3)
    out = np.full((n, 3), np.nan)
    good = np.abs(np.linalg.det(ata)) > 1e-12 * np.maximum(1.0, np.abs(ata).max((-1, -2))) ** 3
    if good.any():
        out[good] = np.linalg.solve(ata[good], atb[good][..., None])[..., 0]
    return out


def _project(points: np.ndarray, focal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ideal-pixel projection: (N, 21, 3) metres -> ((N, 21, 2) px, (N, 21) 1 / clamped depth)."""
    inv_z = 1.0 / np.maximum(points[..., 2], MIN_DEPTH_M)
    return points[..., :2] * inv_z[..., None] * focal, inv_z


def _translation_jacobian(points: np.ndarray, inv_z: np.ndarray, focal: np.ndarray) -> np.ndarray:
    """d(ideal pixel) / d(point) of the projection: (N, 21, 2, 3)."""
    jac = np.zeros(points.shape[:-1] + (2, 3))
    inv_z2 = inv_z ** 2
    jac[..., 0, 0] = focal[0] * inv_z
    jac[..., 1, 1] = focal[1] * inv_z
    jac[..., 0, 2] = -focal[0] * points[..., 0] * inv_z2
    jac[..., 1, 2] = -focal[1] * points[..., 1] * inv_z2
    return jac


def _pose_jacobian(rotated: np.ndarray, points: np.ndarray, inv_z: np.ndarray, focal: np.ndarray) -> np.ndarray:
    """d(ideal pixel) / d(rotation increment, translation): (N, 21, 2, 6), written out.

    With the projection's rows ``j_r`` and the left increment ``d X / d omega = -[R Q]_x``, the
    rotation columns are ``(R Q) x j_r``; the translation columns are ``j_r`` itself."""
    vx, vy, vz = rotated[..., 0], rotated[..., 1], rotated[..., 2]
    inv_z2 = inv_z ** 2
    a, b = focal[0] * inv_z, focal[1] * inv_z                             # d u / d x, d v / d y
    c = -focal[0] * points[..., 0] * inv_z2                              # d u / d z
    e = -focal[1] * points[..., 1] * inv_z2                              # d v / d z
    jac = np.zeros(rotated.shape[:-1] + (2, 6))
    jac[..., 0, 0] = c * vy
    jac[..., 0, 1] = a * vz - c * vx
    jac[..., 0, 2] = -a * vy
    jac[..., 0, 3] = a
    jac[..., 0, 5] = c
    jac[..., 1, 0] = e * vy - b * vz
    jac[..., 1, 1] = -e * vx
    jac[..., 1, 2] = b * vx
    jac[..., 1, 4] = b
    jac[..., 1, 5] = e
    return jac


def _normal_equations(jac: np.ndarray, res: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted Gauss-Newton terms: jac (N, 21, 2, P), res (N, 21, 2), w (N, 21) ->
    (J^T W J (N, P, P), J^T W r (N, P)), as batched matrix products."""
    n, k, _, p = jac.shape
    j2 = jac.reshape(n, 2 * k, p)
    w2 = np.repeat(w, 2, axis=1)[..., None]                              # (N, 42, 1)
    jt_w = np.swapaxes(j2 * w2, 1, 2)                                    # (N, P, 42)
    return jt_w @ j2, (jt_w @ res.reshape(n, 2 * k, 1))[..., 0]


def _gauss_newton_terms(jacobian, fit: _Fit, w: np.ndarray, params: int) -> tuple[np.ndarray, np.ndarray]:
    """J^T W J (N, P, P) and J^T W r (N, P) of every hand-frame, ``jacobian(rows)`` building the
    (n, 21, 2, P) Jacobians of a slice of rows: in chunks of ``JACOBIAN_CHUNK``, so the Jacobians
    (the solver's largest arrays) stay bounded in clip length. Each hand-frame's terms are its own
    rows only, so chunking changes no bit of them."""
    n = len(fit.t)
    h, g = np.empty((n, params, params)), np.empty((n, params))
    for start in range(0, n, JACOBIAN_CHUNK):
        rows = slice(start, start + JACOBIAN_CHUNK)
        h[rows], g[rows] = _normal_equations(jacobian(rows), fit.res[rows], w[rows])
    return h, g


def _residual_norm(residual: np.ndarray) -> np.ndarray:
    """(N, 21, 2) px -> (N, 21) each keypoint's 2-D residual length, px."""
    sq = residual * residual
    return np.sqrt(sq[..., 0] + sq[..., 1])


def _robust_weights(norm: np.ndarray, conf: np.ndarray, settings: LiftSettings) -> np.ndarray:
    """IRLS weights of the Huber loss, from the residual lengths (N, 21): (N, 21)."""
    huber = np.where(norm <= settings.huber_px, 1.0, settings.huber_px / np.maximum(norm, 1e-12))
    return conf * huber / settings.pixel_sigma_px ** 2


def _huber_cost(norm: np.ndarray, conf: np.ndarray, settings: LiftSettings) -> np.ndarray:
    """Per hand-frame robust data cost (N,), from the residual lengths (N, 21)."""
    d = settings.huber_px
    rho = np.where(norm <= d, 0.5 * norm ** 2, d * norm - 0.5 * d * d)
    return (conf * rho).sum(-1) / settings.pixel_sigma_px ** 2


@dataclass(frozen=True)
class _Fit:
    """The current estimate of every hand-frame and its cost. rotvec (N, 3) rad (None in stage 1:
    the estimator's rotation), t (N, 3) m; rotated = R Q and points = R Q + t (N, 21, 3) m; inv_z
    (N, 21) 1/m; res (N, 21, 2) px and its lengths norm (N, 21); cost (N,) robust data cost plus
    the rotation prior. Every field is computed row by row, so rows of two fits can be mixed."""

    rotvec: np.ndarray | None
    t: np.ndarray
    rotated: np.ndarray
    points: np.ndarray
    inv_z: np.ndarray
    res: np.ndarray
    norm: np.ndarray
    cost: np.ndarray

    def where(self, mask: np.ndarray, other: _Fit) -> _Fit:
        """Rows of ``other`` where mask (N,) is true, this fit's elsewhere."""
        if not mask.any():
            return self
        return _Fit(*(None if a is None else np.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)
                      for a, b in zip(vars(self).values(), vars(other).values())))


@dataclass(frozen=True)
class _Problem:
    """What stays fixed during the fit: template (N, 21, 3) m, target (N, 21, 2) ideal px, conf
    (N, 21), focal (2,) px."""

    template: np.ndarray
    target: np.ndarray
    conf: np.ndarray
    focal: np.ndarray
    settings: LiftSettings

    @property
    def inv_var_rot(self) -> float:
        return 1.0 / self.settings.rotation_prior_rad ** 2

    def evaluate(self, rotvec: np.ndarray | None, t: np.ndarray) -> _Fit:
        """The fit at rotation ``rotvec`` (N, 3) (None: unrotated template) and translation t (N, 3)."""
        rotated = self.template if rotvec is None else _rotate(self.template, rotvec)
        points = rotated + t[:, None, :]
        proj, inv_z = _project(points, self.focal)
        res = proj - self.target
        norm = _residual_norm(res)
        cost = _huber_cost(norm, self.conf, self.settings)
        if rotvec is not None:
            cost = cost + 0.5 * self.inv_var_rot * (rotvec ** 2).sum(-1)
        return _Fit(rotvec, t, rotated, points, inv_z, res, norm, cost)


def _translation_step(problem: _Problem, fit: _Fit) -> _Fit:
    """One robust Gauss-Newton step on the translation only (the rotation stays fixed)."""
    h, g = _gauss_newton_terms(lambda r: _translation_jacobian(fit.points[r], fit.inv_z[r], problem.focal), fit,
                               _robust_weights(fit.norm, problem.conf, problem.settings), 3)
    step = -np.linalg.solve(h + 1e-9 * np.eye(3), g[..., None])[..., 0]
    return _accept(lambda tt: problem.evaluate(None, tt), fit, fit.t, step)


def _accept(evaluate, fit: _Fit, x: np.ndarray, step: np.ndarray, halvings: int = 4) -> _Fit:
    """Per hand-frame backtracking from ``fit`` at parameters x (N, P): take the largest of step,
    step/2, ... that does not raise that hand-frame's cost; ``evaluate`` maps parameters to a fit."""
    out = fit
    pending = np.ones(len(x), dtype=bool)
    factor = 1.0
    for _ in range(halvings):
        trial = evaluate(x + factor * step)
        better = pending & (trial.cost <= fit.cost + 1e-12)
        out = out.where(better, trial)
        pending &= ~better
        if not pending.any():
            break
        factor *= 0.5
    return out


def _pose_step(problem: _Problem, fit: _Fit, smooth: _Smoothness | None) -> _Fit:
    """One robust Gauss-Newton step on (rotation, translation) of all hand-frames."""
    rotvec, t = fit.rotvec, fit.t
    if len(t) == 0:
        return fit
    h, g = _gauss_newton_terms(lambda r: _pose_jacobian(fit.rotated[r], fit.points[r], fit.inv_z[r], problem.focal),
                               fit, _robust_weights(fit.norm, problem.conf, problem.settings), 6)
    inv_var_rot = problem.inv_var_rot
    h[:, :3, :3] += inv_var_rot * np.eye(3)
    g[:, :3] += inv_var_rot * rotvec
    h += 1e-9 * np.eye(6)
    if smooth is None:
        step = -np.linalg.solve(h, g[..., None])[..., 0]
    else:
        step = smooth.solve(h, g, t)

    def evaluate(params):
        return problem.evaluate(params[:, :3], params[:, 3:])

    params = np.concatenate([rotvec, t], axis=1)
    # compose the rotation increment on the left: R <- exp(d) R, expressed as a combined rotvec
    from scipy.spatial.transform import Rotation

    new_rot = (Rotation.from_rotvec(step[:, :3]) * Rotation.from_rotvec(rotvec)).as_rotvec()
    combined = np.concatenate([new_rot - rotvec, step[:, 3:]], axis=1)
    if smooth is None:
        return _accept(evaluate, fit, params, combined)
    # coupled frames: backtrack one global step length on the total cost
    base = fit.cost.sum() + smooth.cost(t)
    for factor in (1.0, 0.5, 0.25, 0.125):
        trial = evaluate(params + factor * combined)
        if trial.cost.sum() + smooth.cost(trial.t) <= base + 1e-12:
            return trial
    return fit


def _smoothness_triples(obs: HandObservations, ok: np.ndarray) -> np.ndarray:
    """(M, 3) indices (prev, mid, next) of consecutive lifted frames of one track."""
    idx = np.flatnonzero(ok)
    if len(idx) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    order = idx[np.lexsort((obs.frame[idx], obs.track[idx]))]
    a, b, c = order[:-2], order[1:-1], order[2:]
    same = (obs.track[a] == obs.track[b]) & (obs.track[b] == obs.track[c])
    consecutive = (obs.frame[b] - obs.frame[a] == 1) & (obs.frame[c] - obs.frame[b] == 1)
    keep = same & consecutive
    return np.stack([a[keep], b[keep], c[keep]], axis=1)


class _Smoothness:
    """The acceleration prior on the wrist translation along each hand track, as a block-banded
    addition to the (N, 6, 6) per-frame normal equations.

    triples (M, 3): (prev, mid, next) hand-frames of one track on consecutive frames; with the
    variables in (track, frame) order the coupling stays within a narrow band (a triple spans 3
    adjacent blocks: half-bandwidth 17), and the matrix is symmetric positive definite, so a
    banded Cholesky (LAPACK ``pbsv``) solves it in O(N). The coupling part of the band is the
    same in every iteration and is built once."""

    COEFFS = np.array([1.0, -2.0, 1.0])

    def __init__(self, obs: HandObservations, ok: np.ndarray, sigma_m: float):
        self.n = len(obs)
        self.triples = _smoothness_triples(obs, ok)
        self.inv_var = 1.0 / sigma_m ** 2
        self.order = np.lexsort((obs.frame, obs.track))                # band position -> hand-frame
        self.pos = np.empty(self.n, dtype=np.int64)
        self.pos[self.order] = np.arange(self.n)
        p = self.pos[self.triples]                                      # (M, 3) block positions
        span = int((p.max(1) - p.min(1)).max()) if len(p) else 0
        self.coupling = np.zeros((6 * span + 6, 6 * self.n))            # lower form: band[i - j, j]
        for a in range(3):
            for b in range(3):
                lower = p[:, a] >= p[:, b]
                for axis in range(3):
                    row = 6 * p[lower, a] + 3 + axis
                    col = 6 * p[lower, b] + 3 + axis
                    np.add.at(self.coupling, (row - col, col), self.inv_var * self.COEFFS[a] * self.COEFFS[b])

    @staticmethod
    def build(obs: HandObservations, ok: np.ndarray, sigma_m: float | None) -> _Smoothness | None:
        """None when the prior is off or no track has three consecutive lifted frames."""
        if sigma_m is None:
            return None
        prior = _Smoothness(obs, ok, sigma_m)
        return prior if len(prior.triples) else None

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        """(M, 3) second differences of the translations t (N, 3), metres per frame^2."""
        return (self.COEFFS[None, :, None] * t[self.triples]).sum(1)

    def cost(self, t: np.ndarray) -> float:
        return 0.5 * self.inv_var * float((self.acceleration(t) ** 2).sum())

    def solve(self, h: np.ndarray, g: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The (N, 6) Gauss-Newton step of the normal equations h (N, 6, 6), g (N, 6) plus the prior
        at the current translations t (N, 3)."""
        n, pos = self.n, self.pos
        acc = self.acceleration(t)
        grad = g.copy()
        for a in range(3):
            np.add.at(grad[:, 3:], self.triples[:, a], self.inv_var * self.COEFFS[a] * acc)
        band = self.coupling.copy()
        blocks = h[self.order]                                          # (N, 6, 6) in band order
        for d in range(6):                                              # block diagonal: band[d, 6k + c] = h[k, c + d, c]
            band[d].reshape(n, 6)[:, :6 - d] += np.diagonal(blocks, offset=-d, axis1=1, axis2=2)
        rhs = np.zeros((n, 6))
        rhs[pos] = -grad
        from scipy.linalg import solveh_banded

        step = solveh_banded(band, rhs.reshape(-1), lower=True, check_finite=False)
        return step.reshape(n, 6)[pos]
