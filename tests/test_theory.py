"""Theory references: Hertz closed form against its ODE, the paper's bead, damping, oblique impacts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from demxval.metrics.theory import (
    HertzContact, closed_form, integrate_impact, pair_spin_impact, sliding_threshold,
    sphere_plane_oblique,
)
from demxval.metrics.theory.oblique import SLIP_FACTOR
from demxval.scenarios import physics

# The paper's glass bead (seed NOTES.md): R = 0.4 mm, Y = 65 GPa, nu = 0.25, rho = 2500 kg/m^3.
R, Y, NU, RHO, V = 4e-4, 65e9, 0.25, 2500.0, 0.2
M = physics.sphere_mass(R, RHO)
PAIR = HertzContact.spheres(R, M, Y, NU, R, M, Y, NU)
PLANE = HertzContact.plane(R, M, Y, NU, Y, NU)
BIDISPERSE = HertzContact.spheres(3e-4, physics.sphere_mass(3e-4, RHO), Y, NU, R, M, Y, NU)

#: The ODE is integrated at rtol 1e-12 with event times root-found on the 7th-order dense output;
#: 1e-9 leaves three decades for the accumulated error over ~1000 steps.
ODE_TOL = 1e-9


@pytest.mark.parametrize("contact", [PAIR, PLANE, BIDISPERSE], ids=["pair", "plane", "bidisperse"])
@pytest.mark.parametrize("speed", [0.02, 0.2, 2.0])
def test_elastic_ode_matches_closed_form(contact, speed):
    cf = closed_form(contact, speed)
    h = integrate_impact(contact, speed)
    assert h.duration == pytest.approx(cf.duration, rel=ODE_TOL)
    assert h.max_overlap == pytest.approx(cf.max_overlap, rel=ODE_TOL)
    assert h.max_force == pytest.approx(cf.max_force, rel=ODE_TOL)
    assert h.time_of_max_overlap == pytest.approx(cf.time_of_max, rel=ODE_TOL)
    assert h.restitution == pytest.approx(1.0, abs=ODE_TOL)
    assert h.impulse == pytest.approx(2 * contact.m_star * speed, rel=ODE_TOL)
    assert h.min_force == 0.0 and h.tensile_impulse == 0.0


def test_paper_glass_pair_numbers():
    """R* = 2e-4 m, m* = m / 2, Y* = 34.67 GPa at 0.2 m/s: t_c = 3.3987 us (the brief's ~3.40e-6 s)."""
    assert PAIR.r_star == pytest.approx(2e-4, rel=1e-15)
    assert PAIR.m_star == pytest.approx(M / 2, rel=1e-15)
    assert PAIR.y_star == pytest.approx(Y / (2 * (1 - NU**2)), rel=1e-15)
    cf = closed_form(PAIR, V)
    assert cf.duration == pytest.approx(3.3987090e-6, rel=1e-7)  # values quoted to 8 digits
    assert cf.max_overlap == pytest.approx(2.3094742e-7, rel=1e-7)
    assert cf.max_force == pytest.approx(7.2549678e-2, rel=1e-7)
    assert integrate_impact(PAIR, V).duration == pytest.approx(cf.duration, rel=ODE_TOL)


def test_elastic_history_is_the_universal_curve():
    """In units of (delta_m, delta_m / v) every elastic impact is the same curve: t_c = 2.9432."""
    h = integrate_impact(PAIR, V)
    d_m = closed_form(PAIR, V).max_overlap
    assert h.duration * V / d_m == pytest.approx(physics.HERTZ_DURATION_FACTOR, rel=ODE_TOL)
    # energy is conserved along the history: 1/2 m* ddelta^2 + 2/5 k delta^(5/2) = 1/2 m* v^2
    energy = 0.5 * PAIR.m_star * h.ddelta**2 + 0.4 * PAIR.stiffness * np.maximum(h.delta, 0) ** 2.5
    assert np.max(np.abs(energy / (0.5 * PAIR.m_star * V**2) - 1)) < ODE_TOL


def test_damped_restitution_is_the_input_with_tensile_force():
    """e = 0.9501 (beta = 0.0163): the integrated restitution is 0.9501 to ~1e-11 at any speed.

    That is an exact property of the LIGGGHTS damping law (Antypov & Elliott 2011), not a
    tolerance: with the force clamped at zero, the rebound is faster, e = 0.9506046.
    """
    for speed in (0.02, 0.2, 2.0):
        assert integrate_impact(PAIR, speed, 0.9501).restitution == pytest.approx(0.9501, abs=ODE_TOL)
    clamped = integrate_impact(PAIR, V, 0.9501, "clamped")
    assert clamped.restitution == pytest.approx(0.95060456, abs=1e-8)
    assert integrate_impact(PLANE, 2.0, 0.9501, "clamped").restitution == pytest.approx(
        clamped.restitution, abs=ODE_TOL)


@pytest.mark.parametrize("tensile", ["allowed", "clamped"])
def test_damped_ode_against_a_dimensional_integration(tensile):
    """The dimensionless integration against the paper's law written in SI, integrated by Radau.

    Radau at rtol 1e-10 on the unscaled equation is good to ~1e-8 relative: the tolerance 1e-7.
    """
    e, c = 0.9, PAIR
    beta = physics.beta_from_restitution(e)

    def rhs(t, y):
        d = max(y[0], 0.0)
        f = c.stiffness * d**1.5 + c.damping_coefficient(beta, d) * y[1]
        return [y[1], -(max(f, 0.0) if tensile == "clamped" else f) / c.m_star]

    def sep(t, y):
        return y[0]
    sep.terminal, sep.direction = True, -1
    d_m = closed_form(c, V).max_overlap
    ref = solve_ivp(rhs, (0, 1e-5), [0.0, V], method="Radau", rtol=1e-10, atol=[1e-10 * d_m, 1e-10 * V],
                    events=sep, dense_output=True)
    h = integrate_impact(c, V, e, tensile)
    assert h.duration == pytest.approx(ref.t_events[0][0], rel=1e-7)
    assert h.restitution == pytest.approx(-ref.y_events[0][0][1] / V, rel=1e-7)
    t = np.linspace(0, h.duration, 2001)
    assert np.max(np.abs(ref.sol(t)[0] - h.at(t)[0])) < 1e-7 * d_m
    assert h.max_overlap == pytest.approx(ref.sol(t)[0].max(), rel=1e-6)  # grid maximum, h/2000


def test_damped_peaks_and_impulses():
    h = integrate_impact(PAIR, V, 0.9501)
    assert h.time_of_max_force < h.time_of_max_overlap  # damping adds to the force on approach
    assert h.max_force == pytest.approx(h.force.max(), rel=1e-6)  # 2001-point grid: (pi/2000)^2 / 8
    assert h.min_force < 0.0 and h.tensile_impulse < 0.0
    assert h.impulse == pytest.approx(PAIR.m_star * V * (1 + h.restitution), rel=ODE_TOL)
    assert -h.tensile_impulse / h.impulse == pytest.approx(2.587e-4, rel=1e-3)  # quoted to 4 digits
    clamped = integrate_impact(PAIR, V, 0.9501, "clamped")
    assert clamped.min_force == 0.0 and np.all(clamped.force >= 0.0) and clamped.tensile_impulse == 0.0


def test_body_acceleration_during_the_contact():
    """A constant push is conservative: an elastic bead still leaves at its impact speed, later.

    With damping and a push that out-weighs the rebound, the bodies stay together: an error.
    """
    d_m = closed_form(PLANE, V).max_overlap
    pushed = integrate_impact(PLANE, V, acceleration=0.5 * V**2 / d_m)
    assert pushed.restitution == pytest.approx(1.0, abs=ODE_TOL)
    assert pushed.duration > closed_form(PLANE, V).duration
    with pytest.raises(RuntimeError, match="did not separate"):
        integrate_impact(PLANE, V, 0.5, acceleration=50 * V**2 / d_m)


def test_history_outside_contact_is_free_flight():
    h = integrate_impact(PAIR, V, 0.9)
    delta, rate, force = h.at([-1e-6, 0.0, h.duration, h.duration + 1e-6])
    assert delta[0] == pytest.approx(-V * 1e-6) and rate[0] == V and force[0] == 0.0
    assert delta[3] == pytest.approx(-h.restitution * V * 1e-6) and force[3] == 0.0
    assert rate[3] == pytest.approx(-h.restitution * V, rel=1e-15)


# ---------------------------------------------------------------------------- oblique impacts
def _sliding_sphere(theta, mu, e, tensile="allowed", spin=0.0):
    """Independent time integration of a bead hitting a plane: Hertz normal force (as in the
    engines' law), Coulomb friction mu |F_n| against the slip while it slips, then rolling.

    Returns (v_n out, v_t out, spin out) with spins about a = t x n.
    """
    c, beta = PLANE, physics.beta_from_restitution(e)
    inertia = 0.4 * M * R**2

    def normal_force(d, dd):
        d = max(d, 0.0)
        f = c.stiffness * d**1.5 + c.damping_coefficient(beta, d) * dd
        return max(f, 0.0) if tensile == "clamped" else f

    def rhs(t, y, sliding):
        f = normal_force(y[0], y[1])
        ft = mu * abs(f) * math.copysign(1.0, y[2] + R * y[3]) if sliding else 0.0
        return [y[1], -f / M, -ft / M, -R * ft / inertia]

    def sep(t, y, sliding):
        return y[0]

    def stick(t, y, sliding):
        return y[2] + R * y[3]
    sep.terminal = stick.terminal = True
    sep.direction = -1
    y, t0, sliding = [0.0, V * math.cos(theta), V * math.sin(theta), spin], 0.0, True
    for _ in range(3):
        sol = solve_ivp(rhs, (t0, 1e-4), y, args=(sliding,), method="DOP853", rtol=1e-12,
                        atol=[1e-12 * 3e-7, 1e-12 * V, 1e-12 * V, 1e-12 * V / R],
                        events=[sep, stick] if sliding else [sep])
        y, t0 = sol.y[:, -1], sol.t[-1]
        if sol.t_events[0].size:
            return -y[1], y[2], y[3]
        sliding = False
    raise AssertionError("no separation")


#: both sides integrate the same normal law at rtol 1e-12; the sliding-to-rolling switch is an
#: event located to ~1e-12; 1e-8 relative covers both with margin.
OBLIQUE_TOL = 1e-8


def test_sliding_threshold_is_seven_halves():
    """Slip stops when J_t (1/m + R^2/I) = v_t with J_t = mu m (1 + e) v_n: 1 + 5/2 = 7/2."""
    assert SLIP_FACTOR == pytest.approx(3.5, rel=1e-15)
    assert sliding_threshold(0.22, 0.9501) == pytest.approx(3.5 * 0.22 * 1.9501, rel=1e-15)


@pytest.mark.parametrize("theta_deg", [62.0, 75.0, 85.0])
@pytest.mark.parametrize("e,tensile", [(1.0, "allowed"), (0.9501, "allowed"), (0.9501, "clamped")])
def test_gross_sliding_against_time_integration(theta_deg, e, tensile):
    theta, mu = math.radians(theta_deg), 0.22
    h = integrate_impact(PLANE, V * math.cos(theta), e, tensile)
    factor = 1.0 - 2.0 * h.tensile_impulse / h.impulse
    reb = sphere_plane_oblique(theta, mu, h.restitution, R, V, factor)
    assert reb.regime == "sliding" and math.tan(theta) > sliding_threshold(mu, h.restitution)
    v_n, v_t, w = _sliding_sphere(theta, mu, e, tensile)
    assert reb.normal_velocity == pytest.approx(v_n, rel=OBLIQUE_TOL)
    assert reb.tangential_velocity == pytest.approx(v_t, rel=OBLIQUE_TOL)
    assert reb.angular_velocity == pytest.approx(w, rel=OBLIQUE_TOL)
    if factor == 1.0:  # the textbook forms, with the restitution the normal law gives
        v_n_in, e_n = V * math.cos(theta), h.restitution
        assert reb.tangential_restitution == pytest.approx(1 - mu * (1 + e_n) / math.tan(theta), rel=1e-12)
        assert reb.angular_velocity == pytest.approx(-5 * mu * (1 + e_n) * v_n_in / (2 * R), rel=1e-12)
    assert reb.rebound_angle == pytest.approx(math.atan2(v_t, v_n), rel=OBLIQUE_TOL)


@pytest.mark.parametrize("theta_deg", [10.0, 30.0, 50.0])
def test_rolling_limit_against_time_integration(theta_deg):
    theta, mu, e = math.radians(theta_deg), 0.22, 0.9
    h = integrate_impact(PLANE, V * math.cos(theta), e, "clamped")
    reb = sphere_plane_oblique(theta, mu, h.restitution, R, V)
    assert reb.regime == "rolling"
    assert reb.tangential_restitution == pytest.approx(5 / 7, rel=1e-12)
    assert reb.angular_velocity == pytest.approx(-reb.tangential_velocity / R, rel=1e-12)
    v_n, v_t, w = _sliding_sphere(theta, mu, e, "clamped")
    assert (reb.tangential_velocity, reb.angular_velocity) == pytest.approx((v_t, w), rel=OBLIQUE_TOL)


def test_spinning_sphere_on_a_plane():
    """Backspin on a head-on impact: the slip sets t, the bead leaves sliding or rolling."""
    mu, e = 0.22, 1.0
    for spin in (50.0, 2000.0):  # small spin: slip stops; large: slides throughout
        reb = sphere_plane_oblique(0.0, mu, e, R, V, spin=spin)
        v_n, v_t, w = _sliding_sphere(0.0, mu, e, spin=spin)
        assert (reb.tangential_velocity, reb.angular_velocity) == pytest.approx((v_t, w), rel=OBLIQUE_TOL, abs=1e-12)
        assert reb.regime == ("rolling" if spin == 50.0 else "sliding")


def test_pair_spin_impact():
    mu, e, m, v_n = 0.22, 0.9, M, V
    # opposite spin vectors: the surfaces move together, nothing changes
    calm = pair_spin_impact(v_n, mu, e, m, R, m, R, 100.0, -100.0)
    assert calm.angular_velocities == (100.0, -100.0) and calm.tangential_velocity_changes == (0.0, 0.0)
    # equal spin vectors, fast: gross sliding, each spin loses 5 mu (1 + e) v_n / (4 R)
    w = 4000.0
    fast = pair_spin_impact(v_n, mu, e, m, R, m, R, w, w)
    assert fast.regime == "sliding" and 2 * R * w > sliding_threshold(mu, e) * v_n
    dw = 5 * mu * (1 + e) * v_n / (4 * R)
    assert fast.angular_velocities == pytest.approx((w - dw, w - dw), rel=1e-12)
    assert fast.tangential_velocity_changes == pytest.approx((-mu * (1 + e) * v_n / 2, mu * (1 + e) * v_n / 2), rel=1e-12)
    # slow: slip stops, both leave at 2 w / 7
    slow = pair_spin_impact(v_n, mu, e, m, R, m, R, 100.0, 100.0)
    assert slow.regime == "rolling" and slow.slip == pytest.approx(0.0, abs=1e-12)
    assert slow.angular_velocities == pytest.approx((200.0 / 7, 200.0 / 7), rel=1e-12)
    # a partner of huge mass and radius is the plane
    big = pair_spin_impact(v_n, mu, e, m, R, 1e12 * m, 1e4 * R, 0.0, 0.0, v_t=0.3)
    plane = sphere_plane_oblique(math.atan2(0.3, v_n), mu, e, R, math.hypot(0.3, v_n))
    assert big.angular_velocities[0] == pytest.approx(plane.angular_velocity, rel=1e-9)
    assert 0.3 + big.tangential_velocity_changes[0] == pytest.approx(plane.tangential_velocity, rel=1e-9)


def test_hertz_duration_factor_is_the_gamma_formula():
    """The constant is written out (scipy.special is not imported to validate a scene): it must be
    exactly the double the formula (4/5) sqrt(pi) Gamma(2/5) / Gamma(9/10) gives."""
    import math

    from scipy.special import gamma

    assert physics.HERTZ_DURATION_FACTOR == 0.8 * math.sqrt(math.pi) * gamma(0.4) / gamma(0.9)
