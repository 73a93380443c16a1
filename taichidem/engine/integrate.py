"""Time integration of one particle: semi-implicit Euler (eqs 2.4-2.5) or velocity Verlet, and
the guards a step checks on the way (a non-finite or impossibly energetic particle; a particle
that moved far enough that the lists must be rebuilt)."""
import taichi as ti

from . import layout
from .fields import real_type


def make(cfg, f):
    """`integrate(i, force, moment, dt)` of one Config over its Fields."""
    real = real_type(cfg)
    verlet = cfg.integrator == "verlet"
    skin = cfg.skin

    @ti.func
    def integrate(i, force, moment, dt):
        """Semi-implicit Euler, or velocity Verlet (kick-drift-kick: `v` holds the half-step
        velocity; see pairs.dashpot_velocity). The serial path writes the new state to the *_new
        buffers (later rows still read time-t values), the two-pass paths in place (their forces
        are all computed before any particle moves)."""
        a = force * f.inv_mass[i]
        alpha = moment * f.inv_inertia[i]
        if ti.static(not cfg.rotation):
            alpha = 0.0
        v_next = f.v[i] + a * dt
        w_next = f.omega[i] + alpha * dt
        if ti.static(verlet and cfg.serial):  # a bonded partner's later row still predicts with a(t - dt)
            f.acc_new[i] = a
            f.alpha_new[i] = alpha
        elif ti.static(verlet):
            f.acc[i] = a
            f.alpha[i] = alpha
        # a non-finite velocity, or a kinetic energy above ke_max (J, more than the whole scene
        # can supply, Simulation.kinetic_energy_bound: energy was created): note the lowest such
        # particle. NaN fails every comparison, so `not <` catches NaN and Inf. A rare path, so
        # its atomics cost nothing.
        if not (f.mass[i] * v_next.dot(v_next) + f.inertia[i] * w_next * w_next < 2.0 * f.ke_max[0]):
            ti.atomic_min(f.bad[0], i)
            ti.atomic_or(f.error[0], layout.UNSTABLE)
        x_next = f.x[i] + ti.cast(v_next * dt, ti.f64)
        phi_next = f.phi[i] + ti.cast(w_next * dt, ti.f64)
        if ti.static(cfg.serial):
            f.v_new[i] = v_next
            f.omega_new[i] = w_next
            f.x_new[i] = x_next
            f.phi_new[i] = phi_next
        else:
            f.v[i] = v_next
            f.omega[i] = w_next
            f.x[i] = x_next
            f.phi[i] = phi_next
        moved = ti.cast(x_next - f.x_ref[i], real)
        if moved.dot(moved) > 0.25 * skin * skin:  # moved over skin/2: rebuild next step
            f.moved_far[0] = 1  # every writer writes 1: no atomic (a shared atomic is slow, benchmarks/NOTES.md)

    return integrate
