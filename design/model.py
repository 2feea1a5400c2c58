"""The vessel model in CasADi: the same 3-DOF equations as the truth plant, symbolically.

Symbols (thesis eq. 2-12 in Fossen's form; the thesis prints the sway Coriolis term with the
wrong sign, here it is ``+ m11 u r`` as in Fossen 2011 eq. 6.51):

==========  ===================  ======  ======================================
symbol      code                 unit    meaning
==========  ===================  ======  ======================================
x, y        ``x[0], x[1]``       m       position, local ENU
psi         ``x[2]``             rad     yaw, ENU (0 = east, counter-clockwise)
u, v        ``x[3], x[4]``       m/s     surge, sway through the water (body FLU)
r           ``x[5]``             rad/s   yaw rate (counter-clockwise positive)
T_p, T_s    ``thrust[0], [1]``   N       port and starboard thrust
V_c         ``current``          m/s     water current, ENU
theta       ``model``            --      profile values, ``MODEL_PARAMETER_NAMES`` order
==========  ===================  ======  ======================================

::

    m11 u_dot = T_p + T_s + m22 v r - (X_u + X_|u|u |u|) u
    m22 v_dot =           - m11 u r - (Y_v + Y_|v|v |v|) v
    m33 r_dot = d_p (T_s - T_p) - (m22 - m11) u v - (N_r + N_|r|r |r|) r

``|.|`` is smoothed (sqrt(s^2 + eps^2)) so that the optimiser sees continuous derivatives.
"""

from __future__ import annotations

import casadi as ca

from seadrone.firmware_bridge.vessel.profile import MODEL_PARAMETER_NAMES

NX = 6
NU = 2
NCURRENT = 2
NMODEL = len(MODEL_PARAMETER_NAMES)
SMOOTH_ABS_EPS = 1e-3  # m/s or rad/s: below this the quadratic drag is treated as linear


def smooth_abs(s: ca.SX) -> ca.SX:
    return ca.sqrt(s * s + SMOOTH_ABS_EPS**2)


def vessel_ode(x: ca.SX, thrust: ca.SX, current: ca.SX, model: ca.SX) -> ca.SX:
    """Right-hand side d/dt [x, y, psi, u, v, r]. Pure physics: no integration here."""
    theta = dict(zip(MODEL_PARAMETER_NAMES, ca.vertsplit(model), strict=True))
    m11, m22, m33 = theta["m11_kg"], theta["m22_kg"], theta["m33_kg_m2"]
    psi, u, v, r = x[2], x[3], x[4], x[5]
    port, starboard = thrust[0], thrust[1]
    d_u = (theta["surge_linear_kg_s"] + theta["surge_quadratic_kg_m"] * smooth_abs(u)) * u
    d_v = (theta["sway_linear_kg_s"] + theta["sway_quadratic_kg_m"] * smooth_abs(v)) * v
    d_r = (theta["yaw_linear_kg_m2_s"] + theta["yaw_quadratic_kg_m2"] * smooth_abs(r)) * r
    return ca.vertcat(
        u * ca.cos(psi) - v * ca.sin(psi) + current[0],
        u * ca.sin(psi) + v * ca.cos(psi) + current[1],
        r,
        (port + starboard + m22 * v * r - d_u) / m11,
        (-m11 * u * r - d_v) / m22,
        (theta["arm_m"] * (starboard - port) - (m22 - m11) * u * v - d_r) / m33,
    )


def rk4(x: ca.SX, thrust: ca.SX, current: ca.SX, model: ca.SX, dt_s: float) -> ca.SX:
    """One RK4 step of :func:`vessel_ode` with thrust held over ``dt_s``."""
    k1 = vessel_ode(x, thrust, current, model)
    k2 = vessel_ode(x + 0.5 * dt_s * k1, thrust, current, model)
    k3 = vessel_ode(x + 0.5 * dt_s * k2, thrust, current, model)
    k4 = vessel_ode(x + dt_s * k3, thrust, current, model)
    return x + dt_s / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def discrete_dynamics(dt_s: float, substeps: int = 1) -> ca.Function:
    """F(x, thrust, current, model) -> x after ``dt_s`` seconds, by ``substeps`` RK4 steps."""
    x = ca.SX.sym("x", NX)
    thrust = ca.SX.sym("thrust", NU)
    current = ca.SX.sym("current", NCURRENT)
    model = ca.SX.sym("model", NMODEL)
    h = dt_s / substeps
    xn = x
    for _ in range(substeps):
        xn = rk4(xn, thrust, current, model, h)
    return ca.Function(
        "F", [x, thrust, current, model], [xn], ["x", "thrust", "current", "model"], ["x_next"]
    )
