"""Every tolerance the harness judges by, stated once with its physical justification.

Reports print the tolerance and its reason beside each verdict; tests import them from here.
"""

from __future__ import annotations

# the type lives with the verdicts it sets (judging is metrics' work); re-exported for the reports and tests
from ..metrics.verdict import Tolerance  # noqa: E402

HERTZ_PEAKS = Tolerance(
    "hertz_closed_form", 1e-3,
    "max force, max overlap and contact duration of an elastic impact against closed-form Hertz, "
    "at any dt where an exact second-order engine is within it (coarser: 'too coarse' where the timestep "
    "explains the miss, timestep_explains; else FAIL)",
    "Velocity Verlet (LIGGGHTS, LAMMPS) and leapfrog (YADE) are second-order: the error of these "
    "peak quantities falls as (dt/T_c)^2 and is ~1e-4 at 50 steps per contact; peaks are read "
    "between samples by a parabola through the three samples around the maximum (error "
    "O((dt/T_c)^2) as well). 1e-3 leaves room for the sampled contact start/end.",
)

RESTITUTION = Tolerance(
    "restitution", 5e-3,
    "measured restitution against the damped Hertz model's (the requested e when the tensile force is "
    "allowed; above it when clamped), where an exact second-order engine is within it (coarser: as hertz_closed_form)",
    "The harness maps e to each engine's damping so that the damped Hertz equation gives e; "
    "the measured value differs by the integrator error (second order near e = 1, ~1e-4 at 40 steps; "
    "first order at low e, where a dt that misses this tolerance is reported too coarse, with the dt that "
    "does not) and by whether the damped force may turn attractive (a few 1e-4 at e = 0.95, +0.12 at "
    "e = 0.2: the clamped model is its own reference). 0.5 % is the precision at which a user would call "
    "two engines' dissipation the same.",
)

TIMESTEP_EXPLAINS = Tolerance(
    "timestep_explains", 2.0,
    "how far a miss against theory may go and still be read as the timestep's ('too coarse'), not the "
    "engine's (FAIL): |miss| <= tolerance + this factor x the error an exact second-order engine makes at that "
    "dt (the reference stepped by velocity Verlet, metrics.discrete.timestep_errors); or, where the report has "
    "the engine's run at dt/2, if its Richardson limit m(dt/2) + (m(dt/2) - m(dt)) / (2^p - 1), p = 1 .. 2, "
    "comes within the tolerance (refining would close the miss)",
    "The stepped reference is what LIGGGHTS and LAMMPS give at any dt (tests/test_user_run.py: to the last "
    "digits) and YADE on elastic contacts; a factor 2 leaves room for a second-order scheme with another error "
    "constant (damping at the half step, leapfrog's velocities) without letting a miss of another size pass "
    "as a timestep note: at T_c/6 an exact engine's F_max is +54 % on Chung & Ooi's e = 0.2 (explained), "
    "pybullet's F_max +59 % on a T_c/2000 run is not. Where the run at dt/2 exists the engine's own "
    "convergence tells: an engine whose limit misses the reference converges to another number (a FAIL at any "
    "dt); orders 1 to 2 span the integrators here (second order, first at low e with damping).",
)

COARSE_TIMESTEP = Tolerance(
    "coarse_timestep", 1 / 20,
    "largest timestep, as a fraction of the scene's shortest Hertz contact time, that demxval validate accepts "
    "without a warning (metrics.convergence.timestep_warnings)",
    "The closed-form tolerances hold from T_c/50 (hertz_closed_form); at T_c/20 an exact second-order engine is "
    "already off by 2e-3 in F_max on an elastic impact and by 6 % on a damped one (Chung & Ooi Test 3 at "
    "e = 0.2), at T_c/6 by +54 % (metrics.discrete.timestep_errors). A coarser dt is a choice a user should "
    "make knowingly: the report then reads 'too coarse' wherever the miss is the timestep's.",
)

COARSE_RAYLEIGH = Tolerance(
    "coarse_timestep_rayleigh", 0.5,
    "largest timestep, as a fraction of the Rayleigh time of the smallest particle, that demxval validate "
    "accepts without a warning, for scenes whose contact time is not known (nothing approaches at t = 0)",
    "The Hertz time is the scale where it is known (docs/findings/stability.md: a T_R rule is too strict for stiff slow "
    "contacts and too loose for soft fast ones); where it is not (packings), the packings measured there blow "
    "up from 0.77 T_R and the library runs them at 0.25 T_R: half the Rayleigh time is the last step with a "
    "margin to the first unstable one.",
)

CROSS_ENGINE = Tolerance(
    "cross_engine", 1e-6,
    "the same metric from two engines on the same scene at the same dt",
    "The engines integrate the same Hertz equation with equivalent second-order schemes in double "
    "precision, so their trajectories agree to round-off (~1e-15) as long as they are read at full "
    "precision; 1e-6 absorbs output rounding and the order of floating-point sums.",
)

CROSS_ENGINE_TANGENTIAL = Tolerance(
    "cross_engine_tangential", 2e-2,
    "tangential restitution and rebound spin of the same oblique or spinning scene from two engines at the "
    "same dt (relative)",
    "The exact engines implement one simplified Mindlin law (k_t = 8 G* sqrt(R* delta), Coulomb cap), but each "
    "carries the tangential spring its own way (incremental update, its rotation into the turning contact "
    "plane, where the cap and the tangential damping act): model choices, not round-off, so no round-off "
    "bound holds. While the contact slides throughout, the impulse is mu J_n whatever the spring and they "
    "agree closely; in the stick regime the rebound is the spring's. 2 % is the precision rebound "
    "measurements on glass beads reach (oblique_gross_sliding): engines further apart than that predict "
    "rebounds an experiment tells apart, so they do not simulate the same contact.",
)

CROSS_ENGINE_ANGLE = Tolerance(
    "cross_engine_rebound_angle", 2e-2,
    "rebound angle of the centre's velocity from the normal, same scene, two engines, same dt (absolute, rad)",
    "tan(theta') = e_t tan(theta) / e_n: a relative change x of e_t moves theta' by x sin(theta') cos(theta') "
    "<= x / 2, so at the tangential tolerance (2 %) by at most 0.01 rad; 0.02 rad (1.1 deg) flags what e_t "
    "already does and a rebound on the wrong side of the normal, not a sub-degree difference. Absolute: the "
    "angle passes through zero between the stick and the sliding regimes.",
    absolute=True,
)

OBLIQUE_SLIDING = Tolerance(
    "oblique_gross_sliding", 2e-2,
    "tangential restitution and rebound spin of an oblique or spinning impact in the gross-sliding "
    "regime, against rigid-body impulse theory",
    "While the contact slides throughout, the tangential impulse is mu times the normal impulse "
    "whatever the tangential stiffness, so rigid-body theory holds; the Mindlin spring first has to "
    "load up to the Coulomb limit (a short stick phase at the start of contact) and the contact "
    "normal turns slightly as the bead rolls, each a small fraction of the impulse. 2 % is the "
    "precision rebound measurements on glass beads reach in experiments.",
)

WALL_STRESS = Tolerance(
    "wall_stress", 1e-2,
    "wall stress at the end of a servo stage against its target, and between two runs of one packing",
    "A servo stage ends once its wall is within until.stress_error (0.5 % in the library) of target "
    "with the beads at rest, so the stress then holds; 1 % (the issue's bound) is twice that "
    "criterion, and two runs that both met it differ by at most that.",
)

PACKING_FRACTION_ENGINES = Tolerance(
    "packing_fraction_engines", 1e-2,
    "difference of two engines' mean packing fractions (over seeds) at one stress, absolute",
    "Packings built by the same protocol are samples of one ensemble: their mean packing fractions "
    "differ by the statistical error of the means (seed-to-seed spread ~0.003 at 500 beads) plus "
    "what the contact implementations really do differently (YADE's softer wall contacts, the "
    "damping clamp). 0.01 is the issue's bound and a third of the range frictional bidisperse "
    "packings span (0.60-0.63): a larger difference is a different packing, not noise.",
    absolute=True,
)

MODULI_ENGINES = Tolerance(
    "moduli_engines", 2e-2,
    "constrained and shear modulus of the same shared packing, engine against engine",
    "Every engine starts from the same positions and runs the same protocol, so the contact network "
    "is the same up to the rearrangements of the hold stage (chaotic, but small at rest) and the "
    "wall contact stiffness (YADE, declared); the linear response of one contact network is fixed "
    "by its overlaps. Measured: LIGGGHTS, LAMMPS and YADE within 1.3 % at 10-113 kPa (ci size, docs/findings/packings.md); "
    "2 % separates a different mapping of the contact law from sampling.",
)

REGRESS_DETERMINISTIC = Tolerance(
    "regress_deterministic", 1e-9,
    "a single-contact metric against the committed baseline, same engine version, on a machine whose runs "
    "do not reproduce the baseline's bit for bit",
    "A single contact is not chaotic: the same engine build on the same input reproduces its "
    "trajectory to round-off (~1e-15) on any x86-64 machine. 1e-9 leaves room for libm and "
    "summation-order differences between CPUs and still catches any change of a parameter, a "
    "mapping or a reader (a restitution changed by 1e-6 moves the rebound speed by ~1e-6).",
)

REGRESS_BIT = Tolerance(
    "regress_bit", 1e-12,
    "any metric against the committed baseline on an engine whose pair runs reproduce the baseline's bit "
    "for bit (the baseline's machine, or one with the same floating point)",
    "Same build, same input, same floating point: the engine writes the same bits, and the metrics of "
    "identical outputs differ at most by the summation order of the metric code (~1e-15 with another "
    "numpy). Any change of a parameter, a mapping or the engine moves a packing by far more: one bit "
    "anywhere in a chaotic packing run becomes a new sample (phi moves by ~the seed spread, 0.002-0.005). "
    "Measured on the build machine: every metric of regress-smoke equal to the baseline's (difference 0).",
)

#: seeds of the ensemble tier: a packing that does not reproduce bit for bit is another sample, so
#: the mean over these seeds is compared with the baseline's mean over the same seeds
ENSEMBLE_SEEDS = (1, 2, 3, 4)
#: seed-to-seed standard deviations of the capped regress packing (oedo-smoke-55kpa, stages capped
#: at 2 ms), measured over seeds 1-8 on the build machine, largest over LIGGGHTS, LAMMPS and YADE
#: (phi: 0.0022, 0.0031, 0.0047; core: 0.0047, 0.0047, 0.0056; Z: 0.12, 0.19, 0.14; wall gap /
#: gap: 0.36 %, 0.51 %, 0.79 %; wall stress / target: 12 % on LIGGGHTS, where one seed in 8 ends its
#: capped servo stage at 36 kPa, 1.4 % on LAMMPS, 0.2 % on YADE)
ENSEMBLE_SPREAD = {"packing_fraction": 0.0047, "packing_fraction_core": 0.0056, "coordination": 0.19 / 4,
                   "coordination_nonrattler": 0.09 / 4, "wall_gap": 0.0079, "wall_stress": 0.12}
#: three standard errors of a difference of two means of len(ENSEMBLE_SEEDS) independent samples
ENSEMBLE_FACTOR = 3.0 * (2.0 / len(ENSEMBLE_SEEDS)) ** 0.5


def _ensemble(metric: str, what: str, absolute: bool = False) -> Tolerance:
    sd = ENSEMBLE_SPREAD[metric]
    return Tolerance(
        f"regress_ensemble_{metric}", ENSEMBLE_FACTOR * sd,
        f"{what}: mean over seeds {ENSEMBLE_SEEDS[0]}-{ENSEMBLE_SEEDS[-1]} against the baseline's mean over the "
        "same seeds, on an engine whose runs do not reproduce the baseline bit for bit",
        f"On another CPU a packing run is another sample of the ensemble; the difference of two means of "
        f"{len(ENSEMBLE_SEEDS)} samples has a standard deviation sqrt(2/{len(ENSEMBLE_SEEDS)}) times the seed "
        f"spread ({sd:g}, measured: ENSEMBLE_SPREAD); three of those. A smaller change is below what "
        f"{len(ENSEMBLE_SEEDS)} seeds can see.", absolute=absolute)


REGRESS_ENSEMBLE = {
    "packing_fraction": _ensemble("packing_fraction", "packing fraction, absolute", True),
    "packing_fraction_core": _ensemble("packing_fraction_core", "core packing fraction, absolute", True),
    "coordination": _ensemble("coordination", "coordination, relative to d + 1 = 4"),
    "coordination_nonrattler": _ensemble("coordination_nonrattler", "coordination without rattlers, relative to 4"),
    "wall_gap": _ensemble("wall_gap", "wall gap, relative"),
    "wall_stress": _ensemble("wall_stress", "wall stress, relative to the servo target"),
}

REGRESS_COORDINATION = Tolerance(
    "regress_coordination", 1e-1,
    "a coordination number against the committed baseline on another engine version, relative to d + 1 = 4 "
    "(not to itself, which is ~0 in a loose packing)",
    "Another version makes another sample of the ensemble: the coordination's standard deviation over "
    "seeds is up to 0.19 at smoke size, three of them ~0.1 x 4 for one sample, less for a mean.",
)

TIMESTEP_PEAK = Tolerance(
    "resonance_timestep", 1e-3,
    "a resonance peak frequency at dt against the same peak at dt/2, same packing and drive "
    "(metrics.convergence.timestep_check)",
    "Velocity Verlet and leapfrog integrate each mode of the linearised packing with the dispersion "
    "w_h = (2/dt) arcsin(w dt/2), a relative frequency error (w dt)^2/24: 6e-6 at 23 kHz and 7e-5 "
    "at 80 kHz for dt = 8e-8 s, so a sound run differs from its dt/2 twin by far less than 0.1 %; "
    "what can move a peak more is a dt-dependent contact history (damping treated at the half step, "
    "sliding contacts, rearrangements). 0.1 % is the issue's bound and half the tightest comparison "
    "a converged peak licenses (broadband against stepped sine, target 0.2 %); the peak fit must "
    "resolve it, so a check whose 95 % interval straddles it is reported inconclusive, not passed.",
)

LINEARITY_FREQUENCY = Tolerance(
    "linearity_frequency", 1e-3,
    "departure of a peak frequency from its small-amplitude value that marks the linearity "
    "threshold (metrics.resonance.linearity_threshold; also required: outside 1.96 combined sigma)",
    "A drive that moves a peak by less than 0.1 % can stand for the small-amplitude response in "
    "every comparison the study makes (timestep 0.1 %, broadband against stepped 0.2-0.3 %, engines "
    "1 %), and 0.1 % is finer than the paper's own resolution (shifts below 100 Hz, 0.4-0.5 % of "
    "the 3 lambda/4 peak at 10 kPa), so the threshold is at least as strict as the paper's claim of "
    "linearity at eps_drive = 4.13e-6. The significance test beside it keeps noise from counting "
    "as softening.",
)

RESONANCE_ENGINES = Tolerance(
    "resonance_engines", 1e-2,
    "a resonance peak frequency from two engines probing the same packing with the same drive, at "
    "converged timesteps",
    "Every engine loads the same packing file, so what differs is the contact implementation (the "
    "tangential model's lever arm and dashpot, YADE's clamped damping and its box walls' stiffness "
    "correction) and the loss of the tangential history on reloading, which each engine rebuilds in "
    "its own equilibration: the mode frequencies scale as the square root of the contact stiffness, so "
    "a 2 % difference in the effective stiffness of the network moves them by 1 % (the issue's "
    "target). Agreement counts only where both peaks are converged in dt (TIMESTEP_PEAK).",
)

BROADBAND_STEPPED = Tolerance(
    "broadband_stepped", 3e-3,
    "a peak frequency from the broadband chirp against the stepped sine around it, same engine, "
    "packing and drive amplitude",
    "Both measure the same linear response: the chirp's transfer function over one record, the stepped "
    "sine's steady-state lock-in point by point; the chirp passes a peak of quality factor Q in ~Q/pi "
    "periods, so a peak whose response is not quite linear, or whose fit window differs, can sit a few "
    "tenths of a percent apart. 0.3 % is the issue's bound (its target 0.2 %); ENGINE-NOTES found "
    "0.1-0.2 % on a LIGGGHTS column of this size.",
)

STEPPED_WINDOW = Tolerance(
    "stepped_window", 1e-3,
    "the ring-up stepped sine's f0 (complex single-mode fit) from the last 40 analysed periods against "
    "all of them (>= 100), same runs",
    "A steady state does not depend on how long it is watched: after 5 ring-up times what is left of the "
    "start-up transient is e^-5 of the response, and a drift of the packing under a sustained drive (the "
    "former stepped sine's peak fell the longer it drove, docs/findings/resonance.md) shows as a change "
    "between the two windows. 0.1 % is issue 20's bound, a third of BROADBAND_STEPPED's.",
)

#: the pair report's tolerances, the packings report's, the regression check's
#: the tolerance within which an engine's metric must be converged in dt (its change from dt to dt/2, or at
#: the finest dt of a series its Richardson error estimate from the observed order) for the engines'
#: agreement on it to count: the metric's own tolerance against theory. Engines that integrate the same
#: equation with the same scheme agree to round-off at any dt, also at 1.7 steps per contact where all of
#: them lose a quarter of the energy of an elastic impact; what makes their number physics is that it
#: would not move, by more than what the report calls a miss against theory, were dt halved. The force
#: history is judged by its peak (max_normal_force).
CONVERGED_IN_DT = {"contact_duration": HERTZ_PEAKS, "max_overlap": HERTZ_PEAKS, "max_normal_force": HERTZ_PEAKS,
                   "normal_restitution": RESTITUTION, "force history (max over steps)": HERTZ_PEAKS,
                   "overlap history (max over steps)": HERTZ_PEAKS, "tangential_restitution": OBLIQUE_SLIDING,
                   "rebound_angular_velocity": OBLIQUE_SLIDING, "rebound_angular_velocity_1": OBLIQUE_SLIDING,
                   "rebound_angle": OBLIQUE_SLIDING}

#: the tolerance of each quantity two engines are compared on (same scene, same dt): every quantity a pair
#: scene measures. The normal ones and the histories to round-off (the same Hertz equation, the same
#: scheme); the tangential ones to what separates two contact models (the engines' Mindlin springs differ)
AGREEMENT = {"contact_duration": CROSS_ENGINE, "max_overlap": CROSS_ENGINE, "max_normal_force": CROSS_ENGINE,
             "normal_restitution": CROSS_ENGINE, "force history (max over steps)": CROSS_ENGINE,
             "overlap history (max over steps)": CROSS_ENGINE, "tangential_restitution": CROSS_ENGINE_TANGENTIAL,
             "rebound_angular_velocity": CROSS_ENGINE_TANGENTIAL, "rebound_angular_velocity_1": CROSS_ENGINE_TANGENTIAL,
             "rebound_angle": CROSS_ENGINE_ANGLE}

ALL = (HERTZ_PEAKS, RESTITUTION, CROSS_ENGINE, CROSS_ENGINE_TANGENTIAL, CROSS_ENGINE_ANGLE, OBLIQUE_SLIDING,
       TIMESTEP_EXPLAINS, COARSE_TIMESTEP, COARSE_RAYLEIGH)
PACKINGS = (WALL_STRESS, PACKING_FRACTION_ENGINES, MODULI_ENGINES)
MODE_FIT = Tolerance(
    "mode_fit_r2", 0.5,
    "R^2 of the best ideal profile (lambda/4, 3 lambda/4, 5 lambda/4) fitted to the slabs' strain "
    "amplitudes (metrics.modes.identify_mode): the mode is named only at or above it",
    "R^2 is the share of the slab-to-slab variance of the strain amplitude that the ideal column "
    "profile explains. Below one half, most of the profile is not the mode (slabs thinner than a bead "
    "sample one or two beads each, rattlers, drive nonlinearity): the best of three profiles wins by "
    "a margin that says nothing, so the report says which profile fits best and that the fit is weak, "
    "instead of naming the mode.",
)
RESONANCE = (TIMESTEP_PEAK, LINEARITY_FREQUENCY, RESONANCE_ENGINES, BROADBAND_STEPPED, STEPPED_WINDOW, MODE_FIT)


# ---------------------------------------------------------------------------- health of a run
# stated in metrics.health (the execution layer judges every run by them, and knows no report); listed here
# with every other tolerance
from ..metrics.health import (HEALTH, HEALTH_BOUNDS, HEALTH_ENERGY_GROWTH, HEALTH_OVERLAP,  # noqa: E402,F401
                              HERTZ_SMALL_STRAIN, NETWORK_AT_REST, NOT_AT_REST)

# ----------------------------------------------------------------------------- invariance checks
TRANSLATED_CONTACT = Tolerance(
    "invariance_translation_contact", 1e-8,
    "every single-contact metric of a scene against the same scene translated (scenarios.transforms.SHIFT, "
    "coordinates up to L = 5.3 cm); relative, angles absolute in rad; force histories relative to the peak",
    "Translation changes nothing but the round-off of the positions: a coordinate of magnitude L is "
    "held to u L (u = 2^-53, 5.9e-18 m at L = 5.3 cm) where the scene's own are held to 4e-20 m, and "
    "every metric is a difference of positions on the scale of the peak overlap delta_max (or a "
    "velocity change driven by it). A single elastic contact does not amplify errors, so after N steps "
    "they are at most N u L / delta_max: 9e-9 for the study's scenes (N <= 204 steps, delta_max >= "
    "1.3e-7 m: plane-oblique at 65 deg, T_c/100); 1e-8. Output is read at 17 digits (1e-17 L).",
)

REORDERED_CONTACT = Tolerance(
    "invariance_reordered_contact", 1e-10,
    "every single-contact metric of a scene against the same scene with its particles permuted, its "
    "materials relabelled or its axes turned; relative, angles absolute in rad",
    "The same numbers go through the same operations, in another order at most: a pair has one "
    "contact, so no force sum changes order; what may are the three-term sums of dot products and "
    "norms (components in another order after turning the axes), a rounding of u |x| per step on the "
    "scene's own coordinates |x| <= 4e-4 m: N u |x| / delta_max <= 7e-11 (N <= 204, delta_max >= "
    "1.3e-7 m); 1e-10. Bit-identical results are what an engine that treats axes, particles and types "
    "alike gives.",
)

INVARIANCE_FRACTION = Tolerance(
    "invariance_packing_fraction", 1.7e-2,
    "packing fraction of the periodic smoke cell against its twin (any check), absolute",
    "A packing parts from its twin after a few collisions: the twin's round-off differs (translation, "
    "turned axes), or the order of its force sums does (permutation, on an engine that sums in particle "
    "order), and the granular gas of the approach amplifies the difference to whole diameters by the "
    "end of it (the report's divergence table). So the two are two samples of one ensemble: "
    "per-particle comparison means nothing, and what is compared is ensemble metrics of the final "
    "packing. Two samples differ with standard deviation sqrt(2) sigma; sigma, the seed-to-seed spread "
    "of the packing fraction (seeds 1-6, bench/packing_spread.py --scene smoke), is 0.0025 (LIGGGHTS), "
    "0.0036 (LAMMPS), 0.0054 (YADE), pooled 0.0040 (six samples each: the engines' spreads agree within "
    "their ~30 % uncertainty), so 3 sqrt(2) sigma = 0.017: a pair of samples exceeds it with probability "
    "0.3 % if normal. A larger difference is another packing: the check fails.",
    absolute=True,
)

INVARIANCE_COORDINATION = Tolerance(
    "invariance_coordination", 0.50,
    "coordination number Z of the periodic smoke cell against its twin (any check), absolute",
    "As for the packing fraction, the twin is another sample of the ensemble: Z's seed-to-seed spread "
    "(seeds 1-6, bench/packing_spread.py --scene smoke) is 0.094 (LIGGGHTS), 0.132 (LAMMPS), 0.122 "
    "(YADE), pooled 0.117; 3 sqrt(2) x 0.117 = 0.50.",
    absolute=True,
)

INVARIANCE_BOX_FRACTION = Tolerance(
    "invariance_box_packing_fraction", 4.0e-2,
    "packing fraction of the 40-bead walled box against its twin (any check), absolute",
    "As for the periodic cell (invariance_packing_fraction), but 40 beads two to three deep scatter "
    "much more: the seed-to-seed spread (seeds 1-8, bench/packing_spread.py --scene box-40) is 0.0081 "
    "(LIGGGHTS), 0.0111 (LAMMPS), 0.0087 (YADE), pooled 0.0094, so 3 sqrt(2) sigma = 0.040 (pybullet's "
    "spread not measured: 3-10 min a run here; its twins are judged by the others'). This catches a "
    "gross asymmetry (a wall or the servo on the wrong side, a lost axis), not a subtle one. The box's "
    "coordination is shown, not judged: its spread (0.3-0.67, pooled 0.49) is a third of its value "
    "(Z ~ 1.7), so no bound on it says anything.",
    absolute=True,
)

#: the invariance report's tolerances
INVARIANCE = (TRANSLATED_CONTACT, REORDERED_CONTACT, INVARIANCE_FRACTION, INVARIANCE_COORDINATION,
              INVARIANCE_BOX_FRACTION, WALL_STRESS)
