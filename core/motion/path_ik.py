"""IK along a whole tool path: one continuous joint path, within limits, away from singularities.

The first pose is solved with placo (:class:`IkSolver`, joint limits as constraints) from the
caller's seed, which picks the IK branch. Every later pose starts from a prediction extrapolated
from the three previous solutions; neighbours are about a millimetre apart, so the prediction is
within ~1e-7 of the answer and one Newton step on the pinocchio model lands within round-off of it.
All points are then checked together with batched forward kinematics, and the few that fall short
are iterated (step-limited Newton, then placo from the previous point) before giving up. The branch
cannot change between neighbours, and a 1,000-point path takes milliseconds per hundred points
rather than a placo solve per point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..errors import PlanningError
from ..limits import IK_MAX_JOINT_STEP_RAD, SINGULARITY_MARGIN
from ..robot import FLANGE_FRAME, RobotModel
from .ik import IkSolver
from .kinematics import BatchKinematics
from .surface_path import KIND_NAMES, ToolPath


@dataclass
class PathIkSettings:
    tolerance: float = 1e-9  # a solution is within this of its pose [m, rad] (log6 norm, or position and angle)
    single_step_radius: float = 1e-5  # a prediction this close takes one Newton step (verified after)
    max_iterations: int = 12  # Newton steps per point before placo is tried
    max_step: float = 0.3  # largest Newton step in joint space [rad]
    singularity_margin: float = SINGULARITY_MARGIN  # smallest singular value of the flange Jacobian
    max_joint_step: float = IK_MAX_JOINT_STEP_RAD  # largest joint change between neighbours [rad]


@dataclass
class JointPath:
    """Joint positions for each point of a tool path (same ``s``, ``stops`` and ``kind``).

    ``sigma_min`` is the smallest singular value of the flange Jacobian at each point, kept so a
    picture or a report can show how close the path came to a singularity.
    """

    joint_names: tuple[str, ...]
    q: np.ndarray  # N × dof [rad]
    s: np.ndarray  # N [m]
    stops: np.ndarray
    kind: np.ndarray
    sigma_min: np.ndarray  # N


def _where(path: ToolPath, i: int) -> str:
    return KIND_NAMES.get(int(path.kind[i]), "path")


def solve_path_ik(
    robot: RobotModel,
    path: ToolPath,
    q_seed: np.ndarray,
    *,
    settings: PathIkSettings | None = None,
    ik: IkSolver | None = None,
) -> JointPath:
    """Joint positions for every pose of ``path`` (poses in the robot's ``base`` frame).

    Args:
        robot: the arm, with the tool's ``T_flange_tcp`` set.
        path: TCP poses in ``base`` (use ``ToolPath.transformed(inv(T_world_base))`` for a world path).
        q_seed: a joint state near the wanted branch for the first pose (e.g. the robot's present one).
        ik: a placo solver for ``robot`` to reuse (building one parses the URDF again).

    Raises:
        PlanningError: naming the first path point that is out of reach, beyond a joint limit,
            closer to a singularity than the margin, or where the joints would jump.
    """
    import pinocchio as pin

    settings = settings or PathIkSettings()
    model = robot.model
    data = model.createData()
    frame_id = model.getFrameId(FLANGE_FRAME)
    limits = robot.limits
    # placo and Newton both work on the flange in the URDF's root frame
    T_root_flange = robot.T_world_base @ path.T @ np.linalg.inv(robot.T_flange_tcp)
    targets = [pin.SE3(T) for T in T_root_flange]
    N, dof = path.points, robot.dof
    q = np.empty((N, dof))
    jacobians = np.empty((N, 6, 6))
    ik = ik or IkSolver(robot)
    tolerance2 = settings.tolerance**2
    trust2 = settings.single_step_radius**2
    LOCAL = pin.ReferenceFrame.LOCAL

    def solve6(J: np.ndarray, error: np.ndarray) -> np.ndarray:
        # LAPACK directly: numpy's solve costs five times more for a 6 × 6 system
        step, info = lapack.dgesv(J, error)[2:]
        return step if info == 0 else np.linalg.lstsq(J, error, rcond=1e-9)[0]

    def one_step(i: int, qi: np.ndarray) -> np.ndarray | None:
        """One Newton step from a close prediction (checked for all points together afterwards)."""
        pin.framesForwardKinematics(model, data, qi)
        error = pin.log6(data.oMf[frame_id].actInv(targets[i])).vector
        jacobians[i] = pin.computeFrameJacobian(model, data, qi, frame_id, LOCAL)
        size2 = error @ error
        if size2 < tolerance2:
            return qi
        if size2 > trust2:
            return None
        return qi + solve6(jacobians[i], error)

    def newton(i: int, q0: np.ndarray) -> np.ndarray | None:
        qi = q0.copy()
        for _ in range(settings.max_iterations):
            pin.framesForwardKinematics(model, data, qi)
            error = pin.log6(data.oMf[frame_id].actInv(targets[i])).vector
            J = pin.computeFrameJacobian(model, data, qi, frame_id, LOCAL)
            if error @ error < tolerance2:
                jacobians[i] = J
                return qi
            step = solve6(J, error)
            largest = np.abs(step).max()
            if largest > settings.max_step:
                step *= settings.max_step / largest
            qi = qi + step
        return None

    def fail(i: int, why: str) -> PlanningError:
        return PlanningError(f"IK along the {_where(path, i)}: {why}", index=i, position=tuple(path.T[i, :3, 3]))

    def first_problem(upto: int) -> PlanningError | None:
        """The earliest point before ``upto`` that is near a singularity, beyond a limit, or jumps."""
        if upto <= 0:
            return None
        found: list[tuple[int, int, str]] = []  # (index, precedence, message)
        sigma = np.linalg.svd(jacobians[:upto], compute_uv=False)[:, -1]
        close = np.flatnonzero(sigma < settings.singularity_margin)
        if close.size:
            i = int(close[0])
            found.append(
                (
                    i,
                    0,
                    f"too close to a singularity (smallest Jacobian singular value {sigma[i]:.4f} < margin {settings.singularity_margin})",
                )
            )
        outside = np.argwhere((q[:upto] < limits.lower) | (q[:upto] > limits.upper))
        if outside.size:
            i, j = (int(v) for v in outside[0])
            found.append(
                (i, 1, f"{limits.names[j]} = {q[i, j]:.4f} rad is beyond its limits [{limits.lower[j]:.4f}, {limits.upper[j]:.4f}]")
            )
        jumps = np.abs(np.diff(q[:upto], axis=0))
        over = np.argwhere(jumps > settings.max_joint_step)
        if over.size:
            i, j = (int(v) for v in over[0])
            found.append(
                (
                    i + 1,
                    2,
                    f"{limits.names[j]} would jump by {jumps[i, j]:.3f} rad between neighbouring "
                    f"points (more than {settings.max_joint_step} rad: a branch flip or a singularity)",
                )
            )
        if not found:
            return None
        i, _, message = min(found)
        return fail(i, message)

    def solve_hard(i: int, start: np.ndarray) -> np.ndarray:
        """Newton from ``start``, then placo from the previous point; raises at the first cause."""
        solution = newton(i, start)
        if solution is not None:
            return solution
        try:
            solution = newton(i, ik.solve(path.T[i], q[i - 1] if i > 0 else start))
        except PlanningError as error:
            raise first_problem(i) or fail(i, f"out of reach ({error})") from None
        if solution is None:
            raise first_problem(i) or fail(i, "Newton steps did not converge (out of reach or at a singularity)")
        return solution

    try:
        q[0] = solve_hard(0, ik.solve(path.T[0], np.asarray(q_seed, dtype=float)))
    except PlanningError as error:
        if error.index is not None:
            raise
        raise fail(0, f"out of reach ({error})") from None
    for i in range(1, N):
        # predict from the previous solutions (exact up to the path's third derivative)
        if i >= 3:
            guess = 3.0 * (q[i - 1] - q[i - 2]) + q[i - 3]
        elif i == 2:
            guess = 2.0 * q[1] - q[0]
        else:
            guess = q[0]
        solution = one_step(i, guess)
        q[i] = solution if solution is not None else solve_hard(i, guess)

    # the single steps are verified together; the few that fall short are iterated to convergence
    poses = BatchKinematics(robot).tcp_poses(q)
    position_error = np.linalg.norm(poses[:, :3, 3] - path.T[:, :3, 3], axis=1)
    R_error = np.einsum("kji,kjl->kil", poses[:, :3, :3], path.T[:, :3, :3])
    rotation_error = 0.5 * np.linalg.norm(
        np.stack([R_error[:, 2, 1] - R_error[:, 1, 2], R_error[:, 0, 2] - R_error[:, 2, 0], R_error[:, 1, 0] - R_error[:, 0, 1]], axis=1),
        axis=1,
    )
    for i in np.flatnonzero((position_error > settings.tolerance) | (rotation_error > settings.tolerance)):
        q[i] = solve_hard(int(i), q[i])

    problem = first_problem(N)
    if problem is not None:
        raise problem
    sigma = np.linalg.svd(jacobians, compute_uv=False)[:, -1]
    return JointPath(tuple(robot.joint_names), q, path.s.copy(), path.stops.copy(), path.kind.copy(), sigma)
