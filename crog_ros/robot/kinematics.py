"""FK and IK of one arm on the same URDF the simulator loads (pytorch-kinematics).

IK settings follow the measurements in shared/reference/ros_ur_reference.md §3: lr=1.0 (the
README's 0.2 is slow for the UR), early stopping once any start converges, the current joints
tried alone first so the answer stays on the seed's branch (random restarts only when that
fails), and convergence re-checked by FK. The FK, frame positions and Jacobians this module
asks for itself are numpy on pytorch-kinematics' own chain data (`_NumpyChain`): for the small
batches of planning, torch's per-call overhead made them most of the planning time.
"""
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytorch_kinematics as pk
import torch


@dataclass
class IKConfig:
    num_retries: int = 8  # second-stage starts (when the seed alone failed) ...
    seed_jitter: int = 2  # ... of which this many are the seed plus Gaussian noise
    jitter_std: float = 0.3  # rad
    max_iterations: int = 50
    seed_iterations: int = 15  # stage 1 (seed alone): lr=1 converges in ~7-10 from a near seed
    lr: float = 1.0
    pos_tolerance: float = 1e-3  # m, acceptance threshold of the FK re-check
    rot_tolerance: float = 1e-2  # rad
    polish_iterations: int = 2  # Newton steps on accepted answers (1e-4 m -> ~1e-12 m)
    max_reach: float | None = None  # m from the shoulder; None = sum of the chain's link lengths
    dtype: torch.dtype = torch.float64
    # torch intra-op threads, process-wide (None: leave as is). 2 threads on a loaded 2-core
    # machine made the small batched solves 10x slower than 1.
    num_threads: int | None = 1
    random_seed: int = 0


@dataclass
class IKResult:
    q: np.ndarray | None  # (6,) joint angles, None when nothing converged
    converged: bool
    err_pos: float  # m, FK of q vs target (best attempt when not converged)
    err_rot: float  # rad
    reason: str = ""


def rotation_error(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle of R_a^T R_b, batched over leading axes."""
    cos = (np.einsum("...ij,...ij->...", R_a, R_b) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors of rotations (..., 3, 3) (small and mid angles; not near pi)."""
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], axis=-1) / 2
    s = np.linalg.norm(w, axis=-1, keepdims=True)
    angle = np.arctan2(s, (np.trace(R, axis1=-2, axis2=-1)[..., None] - 1) / 2)
    return w * np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 1.0)


class _NumpyChain:
    """pytorch-kinematics' FK (`chain._fk_impl`) and geometric Jacobian in numpy: the same
    static offsets, joint axes and tree order, so the numbers agree to rounding."""

    def __init__(self, chain):
        self.static = chain._static_offsets.detach().cpu().numpy().astype(np.float64)
        self.jidx = chain._joint_indices_clamped.cpu().numpy()
        self.revolute = (chain.joint_type_indices == 1).cpu().numpy()
        if (chain.joint_type_indices == 2).any():
            raise ValueError("prismatic joints in an arm chain")
        self.parent = chain._direct_parent_idx.cpu().numpy()
        self.order = np.concatenate([lv.cpu().numpy() for lv in chain._bfs_levels])
        axes = chain.axes.detach().cpu().numpy().astype(np.float64)
        axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        K = np.zeros((len(axes), 3, 3))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
        K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = axes[:, 2], -axes[:, 1], axes[:, 0]
        self.K, self.K2 = K, K @ K
        self.index = dict(chain.frame_to_idx)
        self.dof_frames = chain._serial_dof_frame_indices.cpu().numpy()
        self.dof_axes = chain._serial_dof_axes.detach().cpu().numpy().astype(np.float64)
        self.eef = int(chain._serial_eef_frame_idx)

    def all_frames(self, q: np.ndarray) -> np.ndarray:
        """(F, B, 4, 4) base <- frame for joints (B, n)."""
        q = np.asarray(q, np.float64)
        B = q.shape[0]
        c, s = np.cos(q)[..., None, None], np.sin(q)[..., None, None]
        R = np.eye(3) + s * self.K + (1.0 - c) * self.K2  # Rodrigues, (B, n, 3, 3)
        out = np.empty((len(self.static), B, 4, 4))
        for f in self.order:
            p, S = self.parent[f], self.static[f]
            if self.revolute[f]:
                local = np.empty((B, 4, 4))
                local[:, :3, :3] = S[:3, :3] @ R[:, self.jidx[f]]
                local[:, :3, 3], local[:, 3] = S[:3, 3], S[3]
                out[f] = local if p < 0 else out[p] @ local
            else:
                out[f] = S if p < 0 else out[p] @ S
        return out

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, 6, n) geometric Jacobian in the base frame and the (B, 4, 4) tip pose."""
        T = self.all_frames(q)
        tip = T[self.eef]
        Td = T[self.dof_frames]  # (n, B, 4, 4)
        z = np.einsum("nbij,nj->nbi", Td[:, :, :3, :3], self.dof_axes)
        dp = tip[None, :, :3, 3] - Td[:, :, :3, 3]
        J = np.concatenate([np.cross(z, dp), z], axis=2)  # (n, B, 6)
        return J.transpose(1, 2, 0), tip


class ArmKinematics:
    """Serial chain `<prefix>base_link` -> `<prefix><tip>`; all poses are in `<prefix>base_link`."""

    def __init__(self, urdf_path: str | Path, prefix: str = "", tip: str = "tool0",
                 config: IKConfig | None = None):
        self.config = config or IKConfig()
        self.prefix, self.tip = prefix, tip
        if self.config.num_threads:
            torch.set_num_threads(self.config.num_threads)
        text = Path(urdf_path).read_text()
        self.chain = pk.build_serial_chain_from_urdf(text, prefix + tip, prefix + "base_link").to(
            dtype=self.config.dtype)
        self.joint_names = self.chain.get_joint_parameter_names()
        low, high = self.chain.get_joint_limits()
        self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        self._solvers: dict[int, pk.PseudoInverseIK] = {}  # by number of starts
        self._np = _NumpyChain(self.chain)
        # Rigid distances between consecutive frames bound how far the tip gets from the shoulder.
        zero = torch.zeros(1, len(self.joint_names), dtype=self.config.dtype)
        frames = self.chain.forward_kinematics(zero, end_only=False)
        pts = np.array([frames[n].get_matrix()[0, :3, 3].numpy() for n in frames])
        self._shoulder = pts[2]
        self.max_reach = self.config.max_reach or float(np.linalg.norm(np.diff(pts[2:], axis=0),
                                                                       axis=1).sum())

    # ---- forward kinematics -------------------------------------------------------------------
    def fk(self, q) -> np.ndarray:
        """4x4 base_link -> tip for one configuration (6,), or (N,4,4) for a batch (N,6)."""
        q = np.asarray(q, float)
        T = self._np.all_frames(q.reshape(-1, q.shape[-1]))[self._np.eef]
        return T[0] if q.ndim == 1 else T

    # ---- inverse kinematics -------------------------------------------------------------------
    def _retry_configs(self, q_seed: np.ndarray) -> np.ndarray:
        """Second-stage starts: the seed plus noise, then uniform random configurations.
        Drawn from a generator seeded by the call's own seed joints, so an answer depends on
        the question only, not on how many solves came before (reruns give the same plans)."""
        c = self.config
        n_rand = max(c.num_retries - c.seed_jitter, 0)
        key = np.frombuffer(np.round(np.asarray(q_seed, np.float64), 9).tobytes(), np.uint32)
        rng = np.random.default_rng([int(c.random_seed), *key.tolist()])
        jitter = q_seed + rng.normal(0.0, c.jitter_std, (c.seed_jitter, q_seed.size))
        lo, hi = np.maximum(self.low, -math.pi), np.minimum(self.high, math.pi)
        rand = rng.uniform(lo, hi, (n_rand, q_seed.size))
        return np.clip(np.vstack([jitter, rand]), self.low, self.high)

    def _solve(self, targets: np.ndarray, configs: np.ndarray, iterations: int) -> np.ndarray:
        """pk solve of (m,4,4) targets from (m,R,6) starts (each target its own) -> (m, R, 6)
        last iterates."""
        c = self.config
        init = torch.as_tensor(configs, dtype=c.dtype)
        starts = configs.shape[1]
        solver = self._solvers.get(starts)
        if solver is None:
            solver = self._solvers[starts] = pk.PseudoInverseIK(
                self.chain, pos_tolerance=c.pos_tolerance, rot_tolerance=c.rot_tolerance,
                retry_configs=init[0],
                max_iterations=c.max_iterations, lr=c.lr, early_stopping_any_converged=True,
                early_stopping_no_improvement="all",
                # Limits are met by 2 pi wrapping in wrap_near (every joint spans >= 2 pi);
                # pk's clamp-and-refine pass would cost 10 more iterations per solve.
                enforce_joint_limits=False)
        solver.initial_config, solver.max_iterations = init, iterations
        # inference mode skips autograd's version counting: a fifth off each solve, same numbers
        with torch.inference_mode():
            sol = solver.solve(pk.Transform3d(matrix=torch.as_tensor(targets, dtype=c.dtype)))
        return sol.solutions.numpy()

    def _polish(self, qs: np.ndarray, target: np.ndarray) -> np.ndarray:
        """A few undamped Newton steps from (N, 6) joints to one target (4, 4) or one each
        (N, 4, 4): pk stops as soon as the error is under the acceptance tolerance (0.1-1 mm);
        quadratic convergence makes that ~1e-12 m in two steps."""
        qs = np.where(np.isfinite(qs), qs, 0.0)
        for _ in range(self.config.polish_iterations):
            J, T = self._np.jacobian(qs)
            dx = np.concatenate([target[..., :3, 3] - T[:, :3, 3],
                                 rotation_vector(target[..., :3, :3]
                                                 @ T[:, :3, :3].transpose(0, 2, 1))], axis=1)
            JJt = J @ J.transpose(0, 2, 1) + 1e-9 * np.eye(6)
            qs = qs + (J.transpose(0, 2, 1) @ np.linalg.solve(JJt, dx[..., None]))[..., 0]
        return qs

    def wrap_near(self, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Same FK, joints (..., 6) shifted by multiples of 2 pi into the limits and, where the
        limits allow, to the nearest of `reference`."""
        centre = (self.low + self.high) / 2
        q = q + 2 * math.pi * np.round((centre - q) / (2 * math.pi))
        shifted = q + 2 * math.pi * np.round((reference - q) / (2 * math.pi))
        ok = (shifted >= self.low - 1e-9) & (shifted <= self.high + 1e-9)
        return np.where(ok, shifted, q)

    def candidates(self, targets: np.ndarray, q_seed) -> list[np.ndarray]:
        """Every converged IK answer (K_i, 6) per base-frame target (M,4,4), FK-checked and in
        limits, from batched solves started at `q_seed`: one (6,) for all targets or one per
        target (M, 6); empty when none converged. A target's answers do not depend on the
        others in the batch (pk freezes each problem's solution once it converges)."""
        targets = np.asarray(targets, float).reshape(-1, 4, 4)
        seeds = np.broadcast_to(np.asarray(q_seed, float),
                                (len(targets), len(self.joint_names)))
        seeds = np.clip(seeds, self.low, self.high)
        out = [np.empty((0, seeds.shape[1])) for _ in targets]
        self.last_errors = [(math.inf, math.inf)] * len(targets)
        reach = np.linalg.norm(targets[:, :3, 3] - self._shoulder, axis=1)
        todo = np.flatnonzero(reach <= self.max_reach)
        # Stage 1: the seed alone, so its branch wins (with several starts pk stops at the
        # first to converge, which may be a random one). Stage 2 only for the targets left.
        for stage in (1, 2):
            if todo.size == 0:
                break
            if stage == 1:
                configs, iterations = seeds[todo][:, None], self.config.seed_iterations
            else:
                configs = np.stack([self._retry_configs(seeds[i]) for i in todo])
                iterations = self.config.max_iterations
            qs = self._solve(targets[todo], configs, iterations)
            self._accept(qs, targets[todo], seeds[todo], todo, out)
            todo = np.array([i for i in todo if len(out[i]) == 0], dtype=int)
        return out

    def _accept(self, qs: np.ndarray, targets: np.ndarray, seeds: np.ndarray, index,
                out: list) -> None:
        """Polish, FK re-check, limits and finiteness of a solve's iterates (m, R, 6) for
        targets (m, 4, 4) (all in one batch); keep the good ones in ``out[index[row]]``."""
        m, R, n = qs.shape
        T_goal = np.repeat(targets, R, axis=0)
        q = self.wrap_near(self._polish(qs.reshape(-1, n), T_goal), np.repeat(seeds, R, axis=0))
        T = self.fk(q)
        err_pos = np.linalg.norm(T[:, :3, 3] - T_goal[:, :3, 3], axis=1)
        err_rot = rotation_error(T[:, :3, :3], T_goal[:, :3, :3])
        ok = (err_pos <= self.config.pos_tolerance) & (err_rot <= self.config.rot_tolerance)
        ok &= np.all((q >= self.low - 1e-9) & (q <= self.high + 1e-9), axis=1)
        ok &= np.all(np.isfinite(q), axis=1)
        q, ok = q.reshape(m, R, n), ok.reshape(m, R)
        err_pos, err_rot = err_pos.reshape(m, R), err_rot.reshape(m, R)
        for row, i in enumerate(index):
            out[i] = q[row][ok[row]]
            if np.isfinite(err_pos[row]).any():
                best = int(np.nanargmin(err_pos[row] + 0.1 * err_rot[row]))
                if err_pos[row, best] < self.last_errors[i][0]:
                    self.last_errors[i] = (float(err_pos[row, best]), float(err_rot[row, best]))

    def select(self, candidates: np.ndarray, reference, target: np.ndarray | None = None
               ) -> IKResult:
        """The candidate closest to `reference` in joint space (after 2 pi wrapping)."""
        reference = np.asarray(reference, float)
        if len(candidates) == 0:
            return self._failure(target)
        q = self.wrap_near(np.asarray(candidates, float), reference)
        best = q[int(np.argmin(np.linalg.norm(q - reference, axis=1)))]
        if target is None:
            return IKResult(best, True, math.nan, math.nan)
        T = self.fk(best)
        return IKResult(best, True, float(np.linalg.norm(T[:3, 3] - target[:3, 3])),
                        float(rotation_error(T[:3, :3], target[:3, :3])))

    def _failure(self, target) -> IKResult:
        if target is not None:
            reach = float(np.linalg.norm(np.asarray(target)[:3, 3] - self._shoulder))
            if reach > self.max_reach:
                return IKResult(None, False, reach - self.max_reach, math.nan,
                                f"unreachable: target {reach:.3f} m from the shoulder "
                                f"(reach {self.max_reach:.2f} m)")
        return IKResult(None, False, math.nan, math.nan, "no IK solution within "
                        f"{self.config.pos_tolerance * 1000:.0f} mm / "
                        f"{self.config.rot_tolerance} rad inside the joint limits")

    def ik_many(self, targets: np.ndarray, q_seed, references: np.ndarray | None = None
                ) -> list[IKResult]:
        """Solve several base-frame targets (M,4,4) in one batch, all seeded from `q_seed`;
        each answer is the converged solution closest to its reference (default: the seed)."""
        targets = np.asarray(targets, float).reshape(-1, 4, 4)
        cands = self.candidates(targets, q_seed)
        refs = np.broadcast_to(np.asarray(q_seed if references is None else references, float),
                               (len(targets), len(self.joint_names)))
        results = []
        for i, c in enumerate(cands):
            r = self.select(c, refs[i], targets[i])
            if not r.converged and "unreachable" not in r.reason:
                r.err_pos, r.err_rot = self.last_errors[i]
                r.reason += f"; best attempt {r.err_pos * 1000:.1f} mm, {r.err_rot:.3f} rad"
            results.append(r)
        return results

    def ik(self, T_base_target: np.ndarray, q_seed, reference=None) -> IKResult:
        """Pose of the tip in base_link -> joints closest to `reference` (default the seed)."""
        refs = None if reference is None else np.asarray(reference, float)[None]
        return self.ik_many(np.asarray(T_base_target)[None], q_seed, refs)[0]

    def frame_positions(self, q, names: list[str]) -> np.ndarray:
        """Origins of the named links (prefixed) in base_link: (N, len(names), 3)."""
        T = self._np.all_frames(np.atleast_2d(np.asarray(q, float)))
        return T[[self._np.index[n] for n in names]][..., :3, 3].transpose(1, 0, 2)
