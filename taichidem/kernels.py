"""Taichi fields (structure of arrays) and the step kernels.

`Config` is the frozen, compile-time description of a simulation; `Fields` allocates only what
the Config asks for (no bond field for a scene without bonds, no shear history without friction);
`make_kernels` closes the kernels over both, so every `ti.static` branch is fixed at build time.

One step:
  1. neighbour list (Verlet list with a skin), rebuilt only when some particle has moved more
     than skin/2 since the last build, so no contact can be missed in between. A rebuild sorts
     particles into cells by counting sort (serial loops: count, scan, scatter; deterministic, and
     at these sizes cheaper than a parallel dispatch, DESIGN.md), then lists for each particle i
     every particle j > i within R_i + R_j + skin in the 9 cells around it (a half list: each pair
     once, owned by its lower index), and every wall within R_i + skin. Contact history lives in
     the neighbour slots and moves with them at a rebuild. A list longer than its slots raises
     `overflow`; the caller restores the snapshot, regrows and redoes, never truncates.
  2. forces and integration, each pair computed once, in one of three ways that give
     bit-identical results (the same operations in the same order):
     - serial (one thread, many steps per launch): rows in index order; row i adds each pair's
       force on j to j's accumulator, so when i integrates every j < i has added its share;
       new positions go to *_new buffers (later rows still read time-t positions), then commit;
     - two passes: pass 1, every row's own sum and the force of each of its pairs in the slot
       (c_f); pass 2, each particle gathers the slots that list it (its incoming list, built at
       rebuilds: each owner posts its slots, then each list is sorted by owner index) and moves
       in place. No float atomics: the same result whatever the thread schedule. Run either by a team of CPU threads, each on its share of the particles,
       many steps per launch, meeting at spin barriers between the passes (`run_team`), or as
       one parallel launch per step (`run_parallel`: the GPU, and the team's fallback).
"""
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import taichi as ti

from . import laws

# Taichi 1.7's CPU range-for gives each thread at least 512 iterations (measured, benchmarks/NOTES.md:
# a 2-item loop ran on one thread), so the team path gives each of its threads a "lane" of 512.
LANE = 512
# A team thread gives up waiting at a barrier after this many polls (about 1-3 s here).
BARRIER_SPINS = 1 << 27


@dataclass(frozen=True)
class Config:
    n: int  # particles
    slots: int  # neighbour (and contact history) slots per particle
    bond_slots: int  # bond slots per particle (0: no bond fields at all)
    n_walls: int
    grid_origin: tuple  # m
    cell_size: float  # m, >= the largest list distance 2 R_max + skin
    grid_shape: tuple  # cells in x, y
    skin: float  # m
    real: str  # "f32" | "f64"
    normal: str
    damping: str  # "critical" | "restitution" | "none" (effects.damping false -> "none")
    reduced_mass: bool  # dashpot mass: reduced m_i m_j/(m_i+m_j), else 2 m_i m_j/(m_i+m_j)
    beta: float  # restitution dashpot factor
    mu: float
    k_linear: float
    shear_ratio: float  # < 0: per particle (Mindlin from the material)
    gravity: tuple  # m/s^2, (0, 0) when off
    friction: bool
    rotation: bool
    integrator: str
    bond_kn: float = 0.0  # N/m
    bond_shear_ratio: float = 0.0
    bond_rot_ratio: float = 0.0
    serial: bool = True  # the serial path (one thread); else the two-pass fields (team or parallel path)
    team: int = 0  # the two-pass fields: CPU threads of the team path (0: the parallel path, one launch per step)
    uniform: tuple = ()  # (name, value) pairs of the pair constants when all particles are alike
    max_overlap: float = 1.0  # overlap / R* at which a contact stops the run

    @property
    def bonds(self) -> bool:
        return self.bond_slots > 0

    @property
    def dtype(self):
        return ti.f32 if self.real == "f32" else ti.f64


# State that a step changes (and a snapshot saves); everything else is fixed model data.
STATE = ("x", "v", "omega", "phi", "acc", "alpha", "x_ref", "nb_count", "nb_j", "c_touch", "c_en", "c_fn",
         "c_es", "c_fs", "b_es", "b_em", "b_fn", "b_fs", "rebuild", "moved_far", "list_builds")


# Fields that never travel to numpy: per-step scratch, and the cell grid (rebuilt from x).
SCRATCH = ("x_new", "v_new", "omega_new", "phi_new", "cell_count", "cell_start", "particle_cell",
           "cell_particles", "pair_force", "pair_moment", "own_force", "own_moment", "c_f", "in_count", "in_owner",
           "in_slot", "in_stale", "barrier_arrivals", "ke_max")


class Fields:
    """All Taichi fields of one simulation in one SNode tree (freed together by `destroy`), and a
    device-side backup of the state (`backup`, `restore`) to redo a chunk from."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        real, n, S, B, W = cfg.dtype, cfg.n, cfg.slots, cfg.bond_slots, max(cfg.n_walls, 1)
        ncell = cfg.grid_shape[0] * cfg.grid_shape[1]
        fb = ti.FieldsBuilder()
        self.names = []  # the fields that travel to numpy (scratch and cell arrays do not)
        self.layout = {}  # name -> (numpy dtype, shape)
        self._transfer = {}  # (direction, names) -> kernel
        self.nbytes = 0  # bytes of all fields (state, its backup, model data, scratch and grid)

        def add(name, dtype, shape, vec=False):
            for nm in (name, "bak_" + name) if name in STATE else (name,):
                f = ti.Vector.field(2, dtype) if vec else ti.field(dtype)
                fb.dense(ti.ij if len(shape) == 2 else ti.i, shape).place(f)
                setattr(self, nm, f)
                self.nbytes += int(np.prod(shape)) * (2 if vec else 1) * (8 if dtype in (ti.f64, ti.i64) else 4)
            if name in SCRATCH:
                return
            self.names.append(name)
            np_dtype = np.int32 if dtype == ti.i32 else (np.float32 if dtype == ti.f32 else np.float64)
            self.layout[name] = (np_dtype, tuple(shape) + ((2,) if vec else ()))

        # particles: state (changes) and model (fixed)
        # Positions and rotation angles are float64 whatever the precision: at the paper's dt a step
        # moves a particle by about one f32 ulp of a position of 0.3 m (3e-8 m), so f32 positions
        # would round most of each step's motion away (slow particles would not move at all).
        # Relative vectors are formed in f64 and then cast, so contact geometry keeps its digits.
        for name in ("x", "x_ref"):
            add(name, ti.f64, (n,), vec=True)
        add("phi", ti.f64, (n,))
        add("v", real, (n,), vec=True)
        for name in ("omega", "radius", "inv_mass", "mass", "inv_inertia", "inertia", "compliance", "shear_ratio"):
            add(name, real, (n,))
        if cfg.serial:  # the next state, while later rows still read this one (double buffer)
            add("x_new", ti.f64, (n,), vec=True)
            add("phi_new", ti.f64, (n,))
            add("v_new", real, (n,), vec=True)
            add("omega_new", real, (n,))
        add("cluster", ti.i32, (n,))
        if cfg.serial:  # the partners' shares, added by the lower-index owners as they go
            add("pair_force", real, (n,), vec=True)
            add("pair_moment", real, (n,))
        else:  # two passes: each row's own sum, then the partners' shares gathered
            add("own_force", real, (n,), vec=True)
            add("own_moment", real, (n,))
        if cfg.integrator == "verlet":
            add("acc", real, (n,), vec=True)  # a and alpha of the previous step, for the predictor
            add("alpha", real, (n,))
        # cell grid (used at rebuilds only)
        add("cell_count", ti.i32, (ncell,))
        add("cell_start", ti.i32, (ncell,))
        add("particle_cell", ti.i32, (n,))
        add("cell_particles", ti.i32, (n,))
        # neighbour slots: partner j (>= 0 a particle, -1 - w a wall) and that pair's contact:
        # touching now, elastic normal force, total normal force (and shear, with friction)
        add("nb_count", ti.i32, (n,))
        add("nb_j", ti.i32, (n, S))
        add("c_touch", ti.i32, (n, S))
        add("c_en", real, (n, S))
        add("c_fn", real, (n, S))
        if cfg.friction:
            add("c_es", real, (n, S))
            add("c_fs", real, (n, S))
        if not cfg.serial:  # the force of each listed pair on its owner, and who owns i's other pairs
            add("c_f", real, (n, S), vec=True)
            add("in_count", ti.i32, (n,))
            add("in_owner", ti.i32, (n, S))
            add("in_slot", ti.i32, (n, S))
            add("in_stale", ti.i32, (1,))  # the state was written or restored: rebuild in_*, clear c_f
            add("barrier_arrivals", ti.i32, (1,))  # the team's barrier counter (shape (1,): see `barrier`)
            add("team_failed", ti.i32, (1,))  # a thread of the team waited in vain at a barrier
        # bonds (only when a scene has clusters and bonds are on)
        if cfg.bonds:
            add("b_count", ti.i32, (n,))
            add("b_j", ti.i32, (n, B))
            add("b_length", real, (n, B))
            for name in ("b_es", "b_em", "b_fn", "b_fs"):
                add(name, real, (n, B))
        # walls
        add("w_point", ti.f64, (W,), vec=True)
        add("w_normal", real, (W,), vec=True)
        add("w_on", ti.i32, (W,))
        add("w_mu", real, (W,))  # the wall-particle friction coefficient
        # flags: rebuild the lists next step; some particle moved over skin/2 since the last
        # rebuild; the longest list seen (> slots: overflow); the first non-finite particle
        add("rebuild", ti.i32, (1,))
        add("moved_far", ti.i32, (1,))
        add("overflow", ti.i32, (1,))
        add("bad", ti.i32, (1,))  # the lowest particle whose state went non-finite or too fast (n: none)
        add("deep", ti.i32, (1,))  # the lowest particle with an overlap over max_overlap x R* (n: none)
        add("ke_max", real, (1,))  # J, Simulation.kinetic_energy_bound, set before each chunk (scratch)
        add("list_builds", ti.i32, (1,))  # neighbour-list rebuilds so far (LAMMPS's "Neighbor list builds")
        self._tree = fb.finalize()
        self.state_names = [nm for nm in STATE if nm in self.names]
        self._make_backup()

    def _make_backup(self):
        names = self.state_names
        stale = [] if self.cfg.serial else [self.in_stale]
        self.backup = _copier([(getattr(self, nm), getattr(self, "bak_" + nm)) for nm in names], self.cfg.n)
        self.restore = _copier([(getattr(self, "bak_" + nm), getattr(self, nm)) for nm in names], self.cfg.n, stale)

    def destroy(self):
        self._tree.destroy()

    def read(self, names) -> dict:
        """Copy fields to numpy arrays in their own dtype and shape. One packed-transfer kernel
        per set of names and leading size (compiled once; a per-field to_numpy compiles a kernel
        per field, about 0.1 s each)."""
        out = {}
        for lead, group in self._groups(names).items():
            packed = np.zeros((lead, sum(self._width(nm) for nm in group)), dtype=np.float64)
            self._kernel("read", tuple(group), lead)(packed)
            col = 0
            for nm in group:
                dtype, shape = self.layout[nm]
                w = self._width(nm)
                out[nm] = packed[:, col:col + w].reshape(shape).astype(dtype)
                col += w
        return out

    def write(self, arrays: dict):
        """Upload numpy arrays by name (unknown names are ignored); a (n, S_old) slot array goes
        into the first S_old columns, the rest zero."""
        arrays = {nm: a for nm, a in arrays.items() if nm in self.layout}
        for lead, group in self._groups(arrays).items():
            cols = []
            for nm in group:
                dtype, shape = self.layout[nm]
                a = np.asarray(arrays[nm])
                if a.shape != shape and a.ndim == 2 and len(shape) == 2 and shape[1] >= a.shape[1]:
                    full = np.zeros(shape, dtype=a.dtype)
                    full[:, : a.shape[1]] = a
                    a = full
                cols.append(a.reshape(lead, -1).astype(np.float64))
            self._kernel("write", tuple(group), lead)(np.ascontiguousarray(np.concatenate(cols, axis=1)))
        if not self.cfg.serial and arrays:
            self.in_stale[0] = 1  # the neighbour rows may have changed: rebuild who owns whose pairs

    def to_numpy(self) -> dict:
        """Every field that travels (the whole state and model), by name."""
        return self.read(self.names)

    def _width(self, name) -> int:
        return int(np.prod(self.layout[name][1][1:], dtype=np.int64))

    def _groups(self, names) -> dict:
        groups = {}
        for nm in names:
            groups.setdefault(self.layout[nm][1][0], []).append(nm)
        return groups

    def _kernel(self, direction, group, lead):
        key = (direction, group)
        if key not in self._transfer:
            items, col = [], 0
            for nm in group:
                shape = self.layout[nm][1]
                kind = "s" if len(shape) == 1 else ("v" if nm in ("x", "v", "x_ref", "acc", "w_point", "w_normal")
                                                    else "m")
                items.append((getattr(self, nm), col, kind, self._width(nm)))
                col += self._width(nm)
            self._transfer[key] = _transfer_kernel(items, lead, direction == "read")
        return self._transfer[key]


def _transfer_kernel(items, lead, to_numpy: bool):
    """A kernel moving fields to (or from) one packed float64 array of shape (lead, columns);
    float64 holds every f32 and i32 value exactly."""

    @ti.kernel
    def move(a: ti.types.ndarray(dtype=ti.f64, ndim=2)):
        for i in range(lead):
            for fld, c0, kind, w in ti.static(items):
                if ti.static(kind == "s"):
                    if ti.static(to_numpy):
                        a[i, c0] = ti.cast(fld[i], ti.f64)
                    else:
                        fld[i] = ti.cast(a[i, c0], fld.dtype)
                elif ti.static(kind == "v"):
                    for k in ti.static(range(2)):
                        if ti.static(to_numpy):
                            a[i, c0 + k] = ti.cast(fld[i][k], ti.f64)
                        else:
                            fld[i][k] = ti.cast(a[i, c0 + k], fld.dtype)
                else:
                    for k in range(w):
                        if ti.static(to_numpy):
                            a[i, c0 + k] = ti.cast(fld[i, k], ti.f64)
                        else:
                            fld[i, k] = ti.cast(a[i, c0 + k], fld.dtype)

    return move


def _copier(pairs, n, mark=()):
    """A kernel copying each (src, dst) field pair: per-particle rows in one loop, flags after;
    then sets each flag field in `mark` to 1."""
    rows = [(a, b) for a, b in pairs if a.shape[0] == n]
    flags = [(a, b) for a, b in pairs if a.shape[0] != n]

    @ti.kernel
    def copy():
        for i in range(n):
            for a, b in ti.static(rows):
                if ti.static(len(a.shape) == 2):
                    for k in range(a.shape[1]):
                        b[i, k] = a[i, k]
                else:
                    b[i] = a[i]
        for a, b in ti.static(flags):
            b[0] = a[0]
        for m in ti.static(mark):
            m[0] = 1

    return copy


def make_kernels(cfg: Config, f: Fields):
    """Compile the kernels of one Config over one Fields. Returns a namespace of kernels."""
    real = cfg.dtype
    n, S = cfg.n, cfg.slots
    nx, ny = cfg.grid_shape
    ox, oy = cfg.grid_origin
    inv_cell = 1.0 / cfg.cell_size
    skin = cfg.skin
    max_overlap = cfg.max_overlap
    gx, gy = cfg.gravity
    use_gravity = gx != 0.0 or gy != 0.0
    damp = cfg.damping
    verlet = cfg.integrator == "verlet"
    # Under "restitution", beta is calibrated on the secant stiffness of the force law, which is
    # 2/3 of K_n for both Hertzian models (paper: 2/3 Hertz force; hertz: K_n is the tangent).
    k_damp_factor = 2.0 / 3.0 if (damp == "restitution" and cfg.normal != "linear") else 1.0
    uniform = bool(cfg.uniform)  # all particles alike: the pair constants compile in
    serial = cfg.serial
    U = SimpleNamespace(**(dict(cfg.uniform) if uniform else {
        k: 0.0 for k in ("rsum", "E_star", "R_star", "m_d", "ratio", "E_wall", "R", "m", "ratio_wall")}))

    @ti.func
    def cell_of(p):
        cx = ti.math.clamp(ti.cast(ti.floor((p[0] - ox) * inv_cell), ti.i32), 0, nx - 1)
        cy = ti.math.clamp(ti.cast(ti.floor((p[1] - oy) * inv_cell), ti.i32), 0, ny - 1)
        return cx, cy

    @ti.func
    def damping_mass(m_i, m_j):
        """The dashpot's mass: the paper's particle mass, generalised symmetrically to the harmonic
        mean 2 m_i m_j / (m_i + m_j) (= m for equal particles), or the reduced mass."""
        m = m_i * m_j / (m_i + m_j)
        if ti.static(not cfg.reduced_mass):
            m = 2.0 * m
        return m

    @ti.func
    def dashpot_velocity(i, dt):
        """The velocity the dashpots see: v (Euler). Velocity Verlet (kick-drift-kick) keeps the
        half-step velocity v(t - dt/2) in `v`, so that the springs integrate the exact displacement
        v dt, and gives the dashpots the predictor v + a(t - dt) dt / 2 of the synchronous velocity.
        For position-only forces both schemes give the same positions (both are leapfrog)."""
        u = f.v[i]
        if ti.static(verlet):
            u += 0.5 * dt * f.acc[i]
        return u

    @ti.func
    def dashpot_spin(i, dt):
        """The angular velocity the dashpots see (as `dashpot_velocity`)."""
        w = f.omega[i]
        if ti.static(verlet):
            w += 0.5 * dt * f.alpha[i]
        return w

    @ti.func
    def contact_law(overlap, du_n, du_s, v_n, v_s, e_n_old, e_s_old, E_star, R_star, m_d, ratio, sqrt_ratio, mu):
        """Normal and shear force of an ordinary contact (eqs 2.10-2.21).
        du_n, du_s: relative displacement increments over the step (eqs 2.10-2.11, approach
        positive); v_n, v_s: the relative velocities the dashpots see; ratio = K_s / K_n.
        Returns (f_n, f_s, e_n, e_s)."""
        a = laws.contact_radius(R_star, overlap)
        K_n = laws.normal_stiffness(cfg.normal, cfg.k_linear, E_star, a)
        e_n = laws.elastic_normal(cfg.normal, e_n_old, K_n, du_n, E_star, a, overlap)
        f_n = e_n
        eta_n = 0.0
        if ti.static(damp != "none"):
            eta_n = laws.dashpot_coefficient(damp, cfg.beta, m_d, k_damp_factor * K_n)
            f_n = e_n + eta_n * v_n
        f_n = ti.max(f_n, 0.0)  # tension cut-off
        f_s = 0.0
        e_s = 0.0
        if ti.static(cfg.friction):
            K_s = ratio * K_n
            e_s = e_s_old + K_s * du_s
            d_s = 0.0
            if ti.static(damp != "none"):
                d_s = sqrt_ratio * eta_n * v_s  # eta ~ sqrt(K): eta_s = sqrt(K_s / K_n) eta_n
            fe = laws.coulomb(e_s, d_s, mu, f_n)
            f_s = fe[0]
            e_s = fe[1]
        return f_n, f_s, e_n, e_s

    @ti.func
    def relative_motion(i, j, nrm, tan, dt):
        """(du_n, du_s, v_n, v_s) of particle i against j (j < 0: a wall at rest), eqs 2.10-2.11:
        du_n = (du_i - du_j) . n, du_s = (du_i - du_j) . t + R_i dphi_i + R_j dphi_j."""
        rel = f.v[i]
        rel_d = dashpot_velocity(i, dt)
        rot = f.radius[i] * f.omega[i]
        rot_d = f.radius[i] * dashpot_spin(i, dt)
        if j >= 0:
            rel = rel - f.v[j]
            rel_d = rel_d - dashpot_velocity(j, dt)
            rot = rot + f.radius[j] * f.omega[j]
            rot_d = rot_d + f.radius[j] * dashpot_spin(j, dt)
        v_s = 0.0
        v_sd = 0.0
        if ti.static(cfg.friction or cfg.bonds):
            v_s = rel.dot(tan) + rot
            v_sd = rel_d.dot(tan) + rot_d
        return rel.dot(nrm) * dt, v_s * dt, rel_d.dot(nrm), v_sd

    @ti.func
    def sort_into_cells():
        """Counting sort of the particles into cells: count, exclusive scan, scatter (serial code:
        deterministic, and at these sizes cheaper than a parallel dispatch, DESIGN.md)."""
        for i in range(n):  # clear the counts of the cells used last time (O(n))
            f.cell_count[f.particle_cell[i]] = 0
        for i in range(n):
            cx, cy = cell_of(f.x[i])
            c = cy * nx + cx
            f.particle_cell[i] = c
            f.cell_count[c] += 1
        running = 0  # exclusive scan; cell_count becomes the fill pointer
        for c in range(nx * ny):
            f.cell_start[c] = running
            running += f.cell_count[c]
            f.cell_count[c] = 0
        for i in range(n):  # scatter: within a cell, particles stay in index order
            c = f.particle_cell[i]
            f.cell_particles[f.cell_start[c] + f.cell_count[c]] = i
            f.cell_count[c] += 1

    @ti.func
    def rebuild_row(i):
        """Particle i's Verlet list: every particle j > i within R_i + R_j + skin in the 9 cells around,
        every wall within R_i + skin; history moves with the partner. Writes row i only, so the
        rows can be rebuilt inside the parallel force loop."""
        # this particle's history, copied so its slots can be rewritten in place
        n_old = f.nb_count[i]
        old_j = ti.Vector([-2] * S, dt=ti.i32)
        old_touch = ti.Vector([0] * S, dt=ti.i32)
        old_en = ti.Vector([0.0] * S, dt=real)
        old_es = ti.Vector([0.0] * S, dt=real)
        for k in ti.static(range(S)):
            if k < n_old:
                old_j[k] = f.nb_j[i, k]
                old_touch[k] = f.c_touch[i, k]
                old_en[k] = f.c_en[i, k]
                if ti.static(cfg.friction):
                    old_es[k] = f.c_es[i, k]
        xi = f.x[i]
        Ri = f.radius[i]
        found = 0
        cx, cy = cell_of(xi)
        # the 3 x 3 cells around, a row of 3 at a time: cells are numbered along x, so a row's
        # particles are one run of the sorted array (3 short loops instead of 9); then the walls
        for q in range(3 + cfg.n_walls):
            lo = 0
            hi = 0
            if q < 3:
                qy = cy + q - 1
                if 0 <= qy < ny:
                    first = qy * nx + ti.max(cx - 1, 0)
                    last = qy * nx + ti.min(cx + 1, nx - 1)
                    lo = f.cell_start[first]
                    hi = f.cell_start[last] + f.cell_count[last]
            else:
                lo = -1
                hi = 0
            for s in range(lo, hi):
                j = -1 - (q - 3)  # a wall
                near = False
                if s >= 0:
                    j = f.cell_particles[s]
                    if j > i:  # each pair listed once, by its lower index (tested first: half the loads)
                        d = ti.cast(f.x[j] - xi, real)
                        reach = Ri + f.radius[j] + skin
                        near = d.dot(d) < reach * reach
                        if ti.static(cfg.bonds):  # bonded members meet through their bonds only
                            near = near and not (f.cluster[i] >= 0 and f.cluster[i] == f.cluster[j])
                else:
                    w = q - 3
                    near = f.w_on[w] != 0 and ti.cast(xi - f.w_point[w], real).dot(f.w_normal[w]) < Ri + skin
                if near:
                    if found < S:
                        touch = 0
                        e_n = 0.0
                        e_s = 0.0
                        for k in range(n_old):
                            if old_j[k] == j:
                                touch = old_touch[k]
                                e_n = old_en[k]
                                e_s = old_es[k]
                        f.nb_j[i, found] = j
                        f.c_touch[i, found] = touch
                        f.c_en[i, found] = e_n
                        f.c_fn[i, found] = 0.0
                        if ti.static(cfg.friction):
                            f.c_es[i, found] = e_s
                            f.c_fs[i, found] = 0.0
                        if ti.static(not serial):
                            f.c_f[i, found] = ti.Vector([0.0, 0.0], dt=real)
                    found += 1
        f.nb_count[i] = ti.min(found, S)
        if found > S:
            ti.atomic_max(f.overflow[0], found)
        f.x_ref[i] = xi

    @ti.func
    def row_forces(i, dt):
        """Gravity, every listed pair of row i (particles j > i and walls) and i's bonds: returns
        i's force and moment. A pair's force on j, -F, goes to j's accumulator (serial path: j
        integrates after i) or stays in the slot for j to gather (parallel path, c_f)."""
        xi = f.x[i]
        wi = f.omega[i]
        Ri = f.radius[i]
        mi = f.mass[i]
        ci = f.compliance[i]
        force = ti.Vector([0.0, 0.0], dt=real)
        if ti.static(use_gravity):
            force = mi * ti.Vector([gx, gy], dt=real)
        moment = ti.cast(0.0, real)
        too_deep = 0  # some contact of the row is over max_overlap x R*
        for k in range(f.nb_count[i]):
            j = f.nb_j[i, k]
            overlap = 0.0
            nrm = ti.Vector([0.0, 0.0], dt=real)
            E_star = 0.0
            R_star = 0.0
            m_d = 0.0
            ratio = ti.cast(cfg.shear_ratio, real)
            mu = ti.cast(cfg.mu, real)  # between particles; a wall has its own
            if j >= 0:
                d = ti.cast(f.x[j] - xi, real)
                rsum = Ri + f.radius[j]
                if ti.static(uniform):
                    rsum = U.rsum
                dist2 = d.dot(d)
                if dist2 < rsum * rsum:
                    dist = ti.sqrt(dist2)
                    overlap = rsum - dist
                    nrm = d * (1.0 / dist)
                    if ti.static(uniform):  # one material, one radius: the pair's constants compile in
                        E_star, R_star, m_d, ratio = U.E_star, U.R_star, U.m_d, U.ratio
                    else:
                        E_star = 1.0 / (ci + f.compliance[j])
                        R_star = Ri * f.radius[j] / rsum
                        m_d = damping_mass(mi, f.mass[j])
                        if ti.static(cfg.shear_ratio < 0):
                            ratio = 0.5 * (f.shear_ratio[i] + f.shear_ratio[j])
            else:  # a wall: infinite mass and radius, at rest; R* = R_i, E* = 1 / compliance_i
                w = -1 - j
                mu = f.w_mu[w]
                if f.w_on[w] != 0:
                    overlap = Ri - ti.cast(xi - f.w_point[w], real).dot(f.w_normal[w])
                    nrm = -f.w_normal[w]
                    if ti.static(uniform):
                        E_star, R_star, m_d, ratio = U.E_wall, U.R, U.m, U.ratio_wall
                    else:
                        E_star = 1.0 / ci
                        R_star = Ri
                        m_d = mi
                        if ti.static(cfg.shear_ratio < 0):
                            ratio = f.shear_ratio[i]
            if overlap > 0:
                if overlap > max_overlap * R_star:  # about to pass through: the run stops
                    too_deep = 1
                tan = ti.Vector([-nrm[1], nrm[0]])
                du_n, du_s, v_n, v_s = relative_motion(i, j, nrm, tan, dt)
                e_s_old = 0.0
                if ti.static(cfg.friction):
                    e_s_old = f.c_es[i, k]
                sqrt_ratio = ti.sqrt(ratio)
                if ti.static(uniform):
                    sqrt_ratio = ti.sqrt(U.ratio) if j >= 0 else ti.sqrt(U.ratio_wall)
                f_n, f_s, e_n, e_s = contact_law(overlap, du_n, du_s, v_n, v_s, f.c_en[i, k], e_s_old, E_star,
                                                 R_star, m_d, ratio, sqrt_ratio, mu)
                F = -f_n * nrm - f_s * tan  # on i; on j: -F
                force += F
                moment += -Ri * f_s
                if ti.static(serial):
                    if j >= 0:  # the partner's share, added before it integrates
                        f.pair_force[j] -= F
                        f.pair_moment[j] += -f.radius[j] * f_s
                else:
                    f.c_f[i, k] = F
                f.c_touch[i, k] = 1
                f.c_en[i, k] = e_n
                f.c_fn[i, k] = f_n
                if ti.static(cfg.friction):
                    f.c_es[i, k] = e_s
                    f.c_fs[i, k] = f_s
            elif f.c_touch[i, k] != 0:  # the contact opened: it forgets its history
                f.c_touch[i, k] = 0
                f.c_en[i, k] = 0.0
                f.c_fn[i, k] = 0.0
                if ti.static(cfg.friction):
                    f.c_es[i, k] = 0.0
                    f.c_fs[i, k] = 0.0
                if ti.static(not serial):
                    f.c_f[i, k] = ti.Vector([0.0, 0.0], dt=real)

        # bonds: tension allowed, shear not capped, a rotational spring closes the gear mode
        if ti.static(cfg.bonds):
            for k in range(f.b_count[i]):
                j = f.b_j[i, k]
                d = ti.cast(f.x[j] - xi, real)
                dist = d.norm()
                nrm = d / dist
                tan = ti.Vector([-nrm[1], nrm[0]])
                Rj = f.radius[j]
                du_n, du_s, v_n, v_s = relative_motion(i, j, nrm, tan, dt)
                w_rel = dashpot_spin(i, dt) - dashpot_spin(j, dt)
                kn = ti.cast(cfg.bond_kn, real)
                ks = cfg.bond_shear_ratio * kn
                kr = cfg.bond_rot_ratio * kn * Ri * Rj
                m_d = damping_mass(mi, f.mass[j])
                f_n = kn * (f.b_length[i, k] - dist)
                e_s = f.b_es[i, k] + ks * du_s
                e_m = f.b_em[i, k] + kr * (wi - f.omega[j]) * dt
                f_s = e_s
                m_b = e_m
                if ti.static(damp != "none"):
                    f_n += laws.dashpot_coefficient(damp, cfg.beta, m_d, kn) * v_n
                    f_s += laws.dashpot_coefficient(damp, cfg.beta, m_d, ks) * v_s
                    m_b += laws.dashpot_coefficient(damp, cfg.beta, damping_mass(f.inertia[i], f.inertia[j]),
                                                    kr) * w_rel
                f.b_es[i, k] = e_s
                f.b_em[i, k] = e_m
                f.b_fn[i, k] = f_n
                f.b_fs[i, k] = f_s
                force += -f_n * nrm - f_s * tan
                moment += -Ri * f_s - m_b
        if too_deep != 0:  # a rare path (an atomic inside the slot loop broke Vulkan's flags)
            ti.atomic_min(f.deep[0], i)
        return force, moment

    @ti.func
    def integrate(i, force, moment, dt):
        """Semi-implicit Euler (eqs 2.4-2.5), or velocity Verlet (see dashpot_velocity). The serial
        path writes the new state to the *_new buffers (later rows still read time-t values),
        the parallel one in place (its forces are all computed before any particle moves)."""
        a = force * f.inv_mass[i]
        alpha = moment * f.inv_inertia[i]
        if ti.static(not cfg.rotation):
            alpha = 0.0
        v_next = f.v[i] + a * dt
        w_next = f.omega[i] + alpha * dt
        if ti.static(verlet):
            f.acc[i] = a
            f.alpha[i] = alpha
        # a non-finite velocity, or a kinetic energy above ke_max (J, more than the whole scene
        # can supply, Simulation.kinetic_energy_bound: energy was created): note the lowest such
        # particle. NaN fails every comparison, so `not <` catches NaN and Inf. A rare path, so
        # its atomic costs nothing.
        if not (f.mass[i] * v_next.dot(v_next) + f.inertia[i] * w_next * w_next < 2.0 * f.ke_max[0]):
            ti.atomic_min(f.bad[0], i)
        x_next = f.x[i] + ti.cast(v_next * dt, ti.f64)
        phi_next = f.phi[i] + ti.cast(w_next * dt, ti.f64)
        if ti.static(serial):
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
            f.moved_far[0] = 1  # every writer writes 1: no atomic (a shared atomic costs 15 %)

    @ti.func
    def serial_step(dt):
        """One step, rows in index order: when row i integrates, every j < i has added its share."""
        if f.rebuild[0] != 0:
            sort_into_cells()
        for i in range(n):
            if f.rebuild[0] != 0:
                rebuild_row(i)
            force, moment = row_forces(i, dt)
            force += f.pair_force[i]
            moment += f.pair_moment[i]
            f.pair_force[i] = ti.Vector([0.0, 0.0], dt=real)
            f.pair_moment[i] = 0.0
            integrate(i, force, moment, dt)
        for i in range(n):  # commit the double buffer
            f.x[i] = f.x_new[i]
            f.v[i] = f.v_new[i]
            f.omega[i] = f.omega_new[i]
            f.phi[i] = f.phi_new[i]
        update_flags()

    # The two passes of the team and parallel paths, per particle, and the incoming lists between them.
    @ti.func
    def relisting():
        """The incoming lists must be rebuilt this step: a rebuild, or the state was written or restored."""
        return f.rebuild[0] != 0 or f.in_stale[0] != 0

    @ti.func
    def own_pass(i, dt):
        """Pass 1: row i's list (at a rebuild), its own force and moment, each pair's force in c_f;
        when relisting, i's incoming list is emptied for `post_incoming` to refill."""
        if f.rebuild[0] != 0:
            rebuild_row(i)
        elif f.in_stale[0] != 0:  # restored or written: c_f (scratch) may hold a discarded step's forces
            for k in range(S):
                f.c_f[i, k] = ti.Vector([0.0, 0.0], dt=real)
        f.own_force[i], f.own_moment[i] = row_forces(i, dt)
        if relisting():
            f.in_count[i] = 0

    @ti.func
    def post_incoming(i):
        """Row i posts each of its pairs (i, k) to the partner's incoming list. The slot comes from
        an atomic counter, so the arrival order depends on the threads; `sort_incoming` restores
        a fixed one."""
        for k in range(f.nb_count[i]):
            j = f.nb_j[i, k]
            if j >= 0:
                c = ti.atomic_add(f.in_count[j], 1)
                if c < S:
                    f.in_owner[j, c] = i
                    f.in_slot[j, c] = k

    @ti.func
    def sort_incoming(j):
        """j's incoming slots in increasing owner index (insertion sort; an owner lists j once):
        the order in which the serial path adds the shares, so all paths give bit-identical results."""
        for a in range(1, ti.min(f.in_count[j], S)):
            owner, slot = f.in_owner[j, a], f.in_slot[j, a]
            b = a
            while b > 0:
                if f.in_owner[j, b - 1] < owner:
                    break
                f.in_owner[j, b] = f.in_owner[j, b - 1]
                f.in_slot[j, b] = f.in_slot[j, b - 1]
                b -= 1
            f.in_owner[j, b] = owner
            f.in_slot[j, b] = slot

    @ti.func
    def gather_pass(i, dt):
        """Pass 2: particle i adds the shares of the pairs that lower-index particles own, and moves."""
        if relisting():
            sort_incoming(i)
        share = ti.Vector([0.0, 0.0], dt=real)
        share_m = ti.cast(0.0, real)
        if f.in_count[i] > S:
            ti.atomic_max(f.overflow[0], f.in_count[i])
        for c in range(ti.min(f.in_count[i], S)):
            a, k = f.in_owner[i, c], f.in_slot[i, c]
            share -= f.c_f[a, k]
            if ti.static(cfg.friction):
                share_m += -f.radius[i] * f.c_fs[a, k]
        integrate(i, f.own_force[i] + share, f.own_moment[i] + share_m, dt)

    @ti.func
    def update_flags():
        f.list_builds[0] += f.rebuild[0]
        f.rebuild[0] = f.moved_far[0]
        f.moved_far[0] = 0
        if ti.static(not serial):
            f.in_stale[0] = 0

    @ti.kernel
    def run_serial(steps: ti.i32, dt: real):
        ti.loop_config(serialize=True)
        for _ in range(steps):
            serial_step(dt)

    @ti.kernel
    def run_parallel(dt: real):
        """One step as five tasks of one launch: the cell sort (serial, at a rebuild), pass 1, the
        incoming lists posted (at a rebuild), pass 2 (all three parallel), the flags (serial)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            if f.rebuild[0] != 0:
                sort_into_cells()
        for i in range(n):
            own_pass(i, dt)
        for i in range(n):
            if relisting():
                post_incoming(i)
        for i in range(n):
            gather_pass(i, dt)
        ti.loop_config(serialize=True)
        for _ in range(1):
            update_flags()

    T = max(cfg.team, 1)

    @ti.func
    def barrier(b):
        """Wait until all T threads of the team have reached barrier number b of this launch (the
        counter only grows). A thread that has waited BARRIER_SPINS polls gives up and sets
        `team_failed`, and from then on no thread waits: the caller discards the chunk and redoes
        it on the per-step path (a team whose threads never all run would otherwise spin forever).
        The counter is read by an atomic (never cached or hoisted by Taichi or LLVM); keep it a
        field of shape (1,) polled in a non-serial loop, which Taichi does not turn thread-local."""
        ti.atomic_add(f.barrier_arrivals[0], 1)
        spins = 0
        while ti.atomic_add(f.barrier_arrivals[0], 0) < b * T and f.team_failed[0] == 0:
            spins += 1
            if spins > BARRIER_SPINS:
                f.team_failed[0] = 1
                break

    @ti.kernel
    def run_team(steps: ti.i32, dt: real):
        """`steps` steps in one launch by a team of T CPU threads, each on its own share of the
        particles, meeting at spin barriers between the passes (as MPI ranks and OpenMP threads
        do): the threads are woken once per launch, not five times per step (a sleeping vCPU takes
        about 2 ms to wake here, benchmarks/NOTES.md). The same passes as `run_parallel`, so the
        same bit-identical results. Taichi gives a CPU thread at least 512 iterations of a range-for,
        so the team is T lanes of 512 iterations, each running its thread's work once."""
        f.barrier_arrivals[0] = 0
        ti.loop_config(block_dim=LANE)
        for lane in range(T * LANE):
            if lane % LANE == 0:
                t = lane // LANE
                lo = t * n // T
                hi = (t + 1) * n // T
                b = 0
                for s in range(steps):
                    if t == 0:
                        if s > 0:
                            update_flags()
                        if f.rebuild[0] != 0:
                            sort_into_cells()
                    b += 1
                    barrier(b)
                    relist = relisting()
                    for i in range(lo, hi):
                        own_pass(i, dt)
                    b += 1
                    barrier(b)
                    if relist:
                        for i in range(lo, hi):
                            post_incoming(i)
                        b += 1
                        barrier(b)
                    for i in range(lo, hi):
                        gather_pass(i, dt)
                    b += 1
                    barrier(b)
                if t == 0 and steps > 0:
                    update_flags()

    class K:
        pass

    k = K()
    k.run_serial, k.run_parallel, k.run_team = run_serial, run_parallel, run_team
    return k
