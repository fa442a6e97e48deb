"""MJX solver settings of a brax task (``Config.mjx_solver`` / ``mjx_iterations`` /
``mjx_ls_iterations`` / ``mjx_jacobian``): the MJX docs recommend the CG solver and the sparse
Jacobian on TPU, where the Newton solver's dense factorisations are slow."""

from __future__ import annotations

import mujoco

SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}
JACOBIANS = {"auto": mujoco.mjtJacobian.mjJAC_AUTO, "dense": mujoco.mjtJacobian.mjJAC_DENSE,
             "sparse": mujoco.mjtJacobian.mjJAC_SPARSE}


def apply_mjx_options(env, solver: str = "default", iterations: int = 0, ls_iterations: int = 0,
                      jacobian: str = "default"):
    """Sets the solver options of a brax pipeline env's MJX model (``env.sys.opt``) in place and
    returns the env; "default" and 0 keep the task's own value."""
    changes = {}
    if solver != "default":
        changes["solver"] = SOLVERS[solver]
    if iterations:
        changes["iterations"] = iterations
    if ls_iterations:
        changes["ls_iterations"] = ls_iterations
    if jacobian != "default":
        changes["jacobian"] = JACOBIANS[jacobian]
    if changes:
        env.sys = env.sys.replace(opt=env.sys.opt.replace(**changes))
    return env
