"""IK along a whole tool path: one continuous joint path, within limits, away from singularities.

The first pose is solved with placo (:class:`IkSolver`, joint limits as constraints) from the
caller's seed, which picks the IK branch. Every later pose is a few damped Newton steps on the
pinocchio model, started from a prediction extrapolated from the two previous solutions: the
neighbours are millimetres apart, so one or two steps converge to round-off, the branch cannot
change, and a 1,000-point path takes tens of milliseconds instead of seconds. Where Newton does
not converge (a hard turn in the path) placo is tried from the previous solution before giving up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..errors import PlanningError
from ..limits import IK_MAX_JOINT_STEP_RAD, SINGULARITY_MARGIN
from ..robot import FLANGE_FRAME, RobotModel
from .ik import IkSolver
from .surface_path import KIND_NAMES, ToolPath


@dataclass
class PathIkSettings:
    tolerance: float = 1e-10  # Newton stops when |log6 error| is below this [m, rad]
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
    targets = [pin.SE3(T[:3, :3].copy(), T[:3, 3].copy()) for T in T_root_flange]
    N, dof = path.points, robot.dof
    q = np.empty((N, dof))
    jacobians = np.empty((N, 6, 6))
    ik = ik or IkSolver(robot)

    tolerance2 = settings.tolerance**2

    def newton(i: int, q0: np.ndarray) -> np.ndarray | None:
        qi = q0.copy()
        for _ in range(settings.max_iterations):
            pin.framesForwardKinematics(model, data, qi)
            error = pin.log6(data.oMf[frame_id].actInv(targets[i])).vector
            J = pin.computeFrameJacobian(model, data, qi, frame_id, pin.ReferenceFrame.LOCAL)
            if error @ error < tolerance2:
                jacobians[i] = J
                return qi
            # LAPACK directly: numpy's solve costs five times more for a 6 × 6 system
            step, info = lapack.dgesv(J, error)[2:]
            if info != 0:
                step = np.linalg.lstsq(J, error, rcond=1e-9)[0]
            largest = np.abs(step).max()
            if largest > settings.max_step:
                step *= settings.max_step / largest
            qi = qi + step
        return None

    def fail(i: int, why: str) -> PlanningError:
        return PlanningError(f"IK along the {_where(path, i)}: {why}", index=i, position=tuple(path.T[i, :3, 3]))

    def singular(upto: int) -> PlanningError | None:
        """The first point up to ``upto`` inside the singularity margin (the likely cause of a failure)."""
        if upto <= 0:
            return None
        sigma = np.linalg.svd(jacobians[:upto], compute_uv=False)[:, -1]
        close = np.flatnonzero(sigma < settings.singularity_margin)
        if not close.size:
            return None
        i = int(close[0])
        return fail(i, f"too close to a singularity (smallest Jacobian singular value {sigma[i]:.4f} "
                       f"< margin {settings.singularity_margin})")

    for i in range(N):
        if i == 0:
            guess = np.asarray(q_seed, dtype=float)
        elif i == 1:
            guess = q[0]
        else:
            guess = 2.0 * q[i - 1] - q[i - 2]
        solution = newton(i, guess) if i > 0 else None
        if solution is None:
            start = guess if i == 0 else q[i - 1]
            try:
                solution = newton(i, ik.solve(path.T[i], start))
            except PlanningError as error:
                raise singular(i) or fail(i, f"out of reach ({error})") from None
            if solution is None:
                raise singular(i) or fail(i, "Newton steps did not converge (out of reach or at a singularity)")
        q[i] = solution
        outside = np.flatnonzero((solution < limits.lower) | (solution > limits.upper))
        if outside.size:
            j = outside[0]
            raise fail(i, f"{limits.names[j]} = {solution[j]:.4f} rad is beyond its limits "
                          f"[{limits.lower[j]:.4f}, {limits.upper[j]:.4f}]")
        if i > 0:
            jump = np.abs(solution - q[i - 1])
            j = int(np.argmax(jump))
            if jump[j] > settings.max_joint_step:
                raise singular(i + 1) or fail(i, f"{limits.names[j]} would jump by {jump[j]:.3f} rad between neighbouring points "
                              f"(more than {settings.max_joint_step} rad: a branch flip or a singularity)")

    error = singular(N)
    if error is not None:
        raise error
    sigma = np.linalg.svd(jacobians, compute_uv=False)[:, -1]
    return JointPath(tuple(robot.joint_names), q, path.s.copy(), path.stops.copy(), path.kind.copy(), sigma)
