"""`taichidem study accuracy`: what accuracy costs in time, measured.

For each setting (dt as a fraction of the critical estimate, precision, integrator, normal model)
three problems with exact or reference answers:

- impact: two equal particles meeting head-on, no damping, no friction, no gravity. Against
  Hertz theory (m* = m/2, R* = R/2, v = the closing speed; Johnson, Contact Mechanics, 11.2):
  peak overlap d = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5), peak force 4/3 E* sqrt(R*) d^(3/2),
  contact time 0.8 B(2/5, 1/2) d / v = 2.9433 d / v, rebound at v. Each model is also held against its own exact
  solution: the paper's secant stiffness used incrementally, dF = 4/3 E* sqrt(R* d) dd, is
  Hertz with E* x 2/3 (F = 8/9 E* sqrt(R*) d^(3/2)); linear, d = v sqrt(m*/k), t = pi sqrt(m*/k).
  The first is the model's error (what the law itself changes), the second the integration's.
- column: a stack of particles resting on the floor under gravity, settled with damping; the
  contact k-th from the top carries k m g, so its overlap is the law's inverse at that force.
- collapse: a small granular collapse from one settled state; final height, runout and final
  positions against the finest-dt f64 run of the same law and integrator.

dt is a fraction of the critical estimate of the collapse scene (the paper's particles with the
paper's critical damping, 3.76e-5 s; the linear law's own, 5.4e-5 s), the same dt for all three
problems of a law: the paper's 2e-6 s is 0.053 of it. The impact's cost is its stepping time, one
launch per step (so it is launch-bound); the column's, 1e6 steps in one call, is the fair cost.

Kernels compile once per (precision, integrator, law) and problem: dt is a run-time argument,
so a dt sweep only resets the state.
"""
from __future__ import annotations

import contextlib
import csv
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import builder
from .errors import JobFailed, SceneError
from .scene import Scene

SOIL = {"name": "soil", "density": 1909.9, "young_modulus": 4.0e6, "poisson_ratio": 0.28}  # paper Table 4.1
R = 0.002  # m, paper Table 4.1
LINEAR_K = 2 * (1.0 / (2 * (1 - 0.28**2) / 4.0e6)) * 0.1 * R / 2  # N/m, 434: the Hertz tangent stiffness of
# two paper particles at 1 % overlap, 2 E* sqrt(R* 0.01 R*) (as `specimen` takes for a scene)
HERTZ_TIME = 0.8 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)  # 2.9433: t = HERTZ_TIME d_max / v
FRICTION = 0.05  # paper Table 4.1 (the collapse; the impact and the column are frictionless)
IMPACT_SPEED = 0.5  # m/s closing speed


@dataclass(frozen=True)
class Specimen:
    """The particles every problem is made of, passed to each (so studies of several specimens can
    run side by side): a material (a [[materials]] entry, named "soil"), the radius (m), the linear
    law's stiffness (N/m) and the collapse's friction. PAPER is the paper's; `specimen(scene)` takes
    a scene's. Every problem's geometry is sized in radii."""

    soil: dict
    radius: float
    linear_k: float
    friction: float
    # the collapse's grains and rolling resistance (the impact and the column are frictionless
    # spheres: their exact answers are for spheres, and rolling resistance does not act in them)
    grains: str = "spheres"  # "spheres" | "clumps" | "clusters"
    shapes: object = ()  # the grains' shapes (names, or a table of weights), for clumps and clusters
    shape_library: tuple = ()  # the scene's own [[shapes]] tables (raw), which those names may use
    rolling_friction: float = 0.0
    rolling_damping: float = 0.3

    @property
    def e_pair(self) -> float:  # E* of two particles, Pa
        return 1.0 / (2 * (1 - self.soil["poisson_ratio"] ** 2) / self.soil["young_modulus"])

    @property
    def e_wall(self) -> float:  # E* of a particle on a rigid wall, Pa
        return self.soil["young_modulus"] / (1 - self.soil["poisson_ratio"] ** 2)

    @property
    def mass(self) -> float:  # kg, a disk's mass as a sphere's (the simulation's)
        return 4.0 / 3.0 * math.pi * self.radius**3 * self.soil["density"]


PAPER = Specimen(SOIL, R, LINEAR_K, FRICTION)


def specimen(scene: Scene) -> Specimen:
    """The study's specimen from a scene: its first material, the radius of its first generator
    (the smallest of a range; else of its first particle), its friction, its linear stiffness
    (else the Hertz tangent stiffness of two particles at 1 % overlap), and for the collapse the
    first generator's kind of grain and shapes and the scene's rolling resistance."""
    if not scene.materials:
        raise SceneError(scene.source, "materials", "the study needs a material", "add a [[materials]] entry")
    m = scene.materials[0]
    radius = scene.generators[0].radius_range[0] if scene.generators else scene.particles[0].radius
    e_pair = 1.0 / (2 * (1 - m.poisson_ratio**2) / m.young_modulus)
    k = scene.contact.stiffness or 2 * e_pair * 0.1 * radius / 2  # 2 E* sqrt(R* 0.01 R*)
    g = scene.generators[0] if scene.generators else None
    grains = g.kind if g is not None else "spheres"
    rolling = builder.rolling_on(scene)
    return Specimen({"name": "soil", "density": m.density, "young_modulus": m.young_modulus,
                     "poisson_ratio": m.poisson_ratio}, radius, float(k), scene.contact.friction, grains,
                    (g.shapes if isinstance(g.shapes, tuple) else dict(g.shapes)) if grains != "spheres" else (),
                    tuple(scene.raw.get("shapes", ())), scene.contact.rolling_friction if rolling else 0.0,
                    scene.contact.rolling_damping)


def _scene(particles, normal, integrator, precision, walls=(), gravity=(0.0, 0.0), damping="none",
           friction=0.0, domain=None, sp: Specimen = PAPER) -> Scene:
    R = sp.radius
    domain = domain or ((-25 * R, -25 * R), (25 * R, 25 * R))
    return Scene.from_dict({
        "simulation": {"dt": 1e-6, "precision": precision, "gravity": list(gravity), "integrator": integrator},
        "domain": {"min": list(domain[0]), "max": list(domain[1])},
        "contact": {"normal": normal, "damping": damping, "friction": friction,
                    **({"stiffness": sp.linear_k} if normal == "linear" else {})},
        "materials": [sp.soil], "walls": [dict(w) for w in walls],
        "particles": [{"material": "soil", "radius": R, **p} for p in particles]})


def impact_theory(normal: str, hertz: bool = False, sp: Specimen = PAPER) -> dict:
    """Peak overlap (m), peak force (N), contact time (s), rebound speed (m/s) of the head-on
    impact for a law's exact solution (or Hertz's, hertz=True)."""
    m_star, r_star, v, k = sp.mass / 2, sp.radius / 2, IMPACT_SPEED, sp.linear_k
    if normal == "linear" and not hertz:
        d = v * math.sqrt(m_star / k)
        return {"overlap": d, "force": k * d, "time": math.pi * math.sqrt(m_star / k), "rebound": v}
    e = sp.e_pair * (2.0 / 3.0 if normal == "paper" and not hertz else 1.0)
    d = (15 * m_star * v * v / (16 * e * math.sqrt(r_star))) ** 0.4
    return {"overlap": d, "force": 4.0 / 3.0 * e * math.sqrt(r_star) * d**1.5, "time": HERTZ_TIME * d / v, "rebound": v}


def column_theory(normal: str, n: int, sp: Specimen = PAPER) -> np.ndarray:
    """Overlaps (m) of the contacts of a resting column of n, bottom (the floor's) first."""
    m, g = sp.mass, 9.81
    out = []
    for k in range(n, 0, -1):  # the floor carries n m g, the top pair m g
        F = k * m * g
        e, r = (sp.e_wall, sp.radius) if k == n else (sp.e_pair, sp.radius / 2)
        if normal == "linear":
            out.append(F / sp.linear_k)
        else:
            coeff = (8.0 / 9.0 if normal == "paper" else 4.0 / 3.0) * e * math.sqrt(r)
            out.append((F / coeff) ** (2.0 / 3.0))
    return np.array(out)


class _Problem:
    """One problem's Simulation for a (law, integrator, precision), reset for each dt."""

    def __init__(self, scene: Scene, sp: Specimen = PAPER):
        from .simulation import Simulation

        self.sp = sp
        self.sim = Simulation(scene)
        self.start = self.sim.fields.to_numpy()
        self.crit = builder.critical_dt(scene, self.sim.bodies)

    def reset(self, dt: float):
        sim = self.sim
        sim.fields.write(self.start)
        sim.time, sim.steps, sim.step_wall_s, sim.dt = 0.0, 0, 0.0, dt


def run_impact(p: _Problem, dt: float, expected_time: float) -> dict:
    """Step through the impact; contact start and end are interpolated between steps from the gap
    (so the contact time is not quantised to dt); the peaks are the largest seen at a step."""
    p.reset(dt)
    sim, R = p.sim, p.sp.radius
    peak_d = peak_f = 0.0
    t_on = t_off = None
    prev = None  # (time, overlap) of the last step
    for _ in range(int((0.2 * R / IMPACT_SPEED + 5 * expected_time) / dt) + 10):  # the approach, then the contact
        sim.step(1)
        x = sim.state()["x"]
        d = 2 * R - float(np.linalg.norm(x[1] - x[0]))
        if d > 0:
            peak_d = max(peak_d, d)
            c = sim.contacts()
            if len(c["i"]):
                peak_f = max(peak_f, float(c["normal_force"][0]))
            if t_on is None and prev is not None:
                t_on = prev[0] + dt * (-prev[1]) / (d - prev[1])
        elif t_on is not None:
            t_off = prev[0] + dt * prev[1] / (prev[1] - d)
            break
        prev = (sim.time, d)
    v = sim.state()["v"]
    return {"overlap": peak_d, "force": peak_f, "time": (t_off or sim.time) - (t_on or 0.0),
            "rebound": float(v[1, 0] - v[0, 0]), "steps": sim.steps, "step_wall_s": sim.step_wall_s}


def _impact_scene(normal, integrator, precision, sp: Specimen = PAPER):
    R = sp.radius
    gap = 0.2 * R
    v = IMPACT_SPEED / 2
    return _scene([{"x": -R - gap / 2, "y": 0.0, "vx": v}, {"x": R + gap / 2, "y": 0.0, "vx": -v}],
                  normal, integrator, precision, sp=sp)


def _column_scene(normal, integrator, precision, n=8, sp: Specimen = PAPER):
    # stacked touching (no overlap), settled by critical damping
    R = sp.radius
    ps = [{"x": 0.0, "y": R + 2 * R * k} for k in range(n)]
    return _scene(ps, normal, integrator, precision, walls=[{"name": "floor", "point": [0, 0], "normal": [0, 1]}],
                  gravity=(0.0, -9.81), damping="critical", domain=((-25 * R, -5 * R), (25 * R, 25 * R)), sp=sp)


def run_column(p: _Problem, dt: float, normal: str) -> dict:
    p.reset(dt)
    sim = p.sim
    sim.step(max(1, round(0.3 / dt)))  # settled (the energy left: benchmarks/NOTES.md, "The accuracy study")
    c = sim.contacts()
    ybase = np.where(c["j"] < 0, -1.0, sim.state()["x"][c["i"], 1])  # floor contact first, then upwards
    overlap = c["overlap"][np.argsort(ybase)]
    theory = column_theory(normal, sim.config.n, p.sp)
    if len(overlap) != len(theory):
        return {"column_error": float("inf"), "step_wall_s": sim.step_wall_s}
    return {"column_error": float(np.max(np.abs(overlap - theory) / theory)), "step_wall_s": sim.step_wall_s}


def collapse_width(sp: Specimen) -> float:
    """m: the collapse column's width, 10 R (2 cm for the paper's particles); 30 R for grains of
    several members (a third as many), so that a few grains fit across."""
    return (10 if sp.grains == "spheres" else 30) * sp.radius


def _collapse_scene(normal, integrator, precision, count, sp: Specimen = PAPER):
    R = sp.radius
    width = collapse_width(sp)
    grains = {"kind": "spheres", "count": count} if sp.grains == "spheres" else \
        {"kind": sp.grains, "count": max(1, count // 3),
         "shapes": dict(sp.shapes) if isinstance(sp.shapes, dict) else list(sp.shapes)}
    rolling = {"rolling_friction": sp.rolling_friction, "rolling_damping": sp.rolling_damping} \
        if sp.rolling_friction > 0 else {}
    return Scene.from_dict({
        "simulation": {"dt": "auto", "precision": precision, "integrator": integrator, "seed": 5},
        "domain": {"min": [-100 * R, -5 * R], "max": [width + 100 * R, 100 * R]},
        "contact": {"normal": normal, "friction": sp.friction, **rolling,
                    **({"stiffness": sp.linear_k} if normal == "linear" else {})},
        "materials": [sp.soil],
        "walls": [{"name": "floor", "point": [0, 0], "normal": [0, 1]},
                  {"name": "left", "point": [0, 0], "normal": [1, 0]},
                  {"name": "right", "point": [width, 0], "normal": [-1, 0]}],
        "generators": [{"radius": R, "material": "soil", "region": [[0, 0], [width, 95 * R]], "spacing": 1.1,
                        **grains}],
        **({"shapes": [dict(t) for t in sp.shape_library]} if sp.shape_library else {})})


class _Collapse(_Problem):
    """The settled state (filled once per law, f64) collapsing for `duration` s."""

    def __init__(self, scene: Scene, settled: dict, duration: float, sp: Specimen = PAPER):
        super().__init__(scene, sp)
        common = {k: v for k, v in settled.items() if k in self.sim.fields.layout and
                  self.sim.fields.layout[k][1] == v.shape}
        self.start = {**self.start, **common}
        self.duration = duration
        self.right = collapse_width(sp)

    def run(self, dt: float) -> dict:
        self.reset(dt)
        sim = self.sim
        sim.remove_walls(["left", "right"])
        sim.step(max(1, round(self.duration / dt)))
        st = sim.state()
        x, rad = st["x"], st["radius"]
        return {"x": x, "height": float((x[:, 1] + rad).max()), "runout": float((x[:, 0] + rad).max() - self.right),
                "steps": sim.steps, "step_wall_s": sim.step_wall_s, "n": sim.config.n}


def settle(normal: str, count: int, sp: Specimen = PAPER) -> dict:
    """The collapse problem's initial state for a law: poured and settled in f64 (at dt = auto)."""
    from .simulation import Simulation

    sc = _collapse_scene(normal, "euler", "f64", count, sp)
    sim = Simulation(sc)
    for _ in range(200):
        sim.step(max(1, round(0.005 / sim.dt)))
        if np.linalg.norm(sim.state()["v"], axis=1).max() < 1e-3:
            break
    return sim.fields.to_numpy()


FULL = {"fractions": (0.008, 0.02, 0.053, 0.1, 0.25, 0.5, 1.0), "precisions": ("f32", "f64"),
        "integrators": ("euler", "verlet"), "normals": ("paper", "hertz", "linear"), "count": 60, "duration": 0.2}
QUICK = {"fractions": (0.008, 0.053, 0.25, 1.0), "precisions": ("f32", "f64"), "integrators": ("euler",),
         "normals": ("paper", "hertz"), "count": 30, "duration": 0.05}

COLUMNS = ["normal", "integrator", "precision", "dt_fraction", "dt_s", "impact_overlap_error", "impact_force_error",
           "impact_time_error", "impact_rebound_error", "impact_force_vs_hertz", "column_overlap_error",
           "collapse_height_error", "collapse_runout_error", "collapse_position_error_R", "collapse_wall_s",
           "collapse_particle_steps_per_s", "impact_wall_s", "column_wall_s"]


def settle_job(normal: str, count: int, specimen: dict, path: str) -> dict:
    """A job (runner.call, its own process): the collapse's settled state for a law, to `path` (npz)."""
    from .simulation import init_taichi

    init_taichi("cpu", "f64")
    np.savez(path, **settle(normal, count, _specimen_from(specimen)))
    return {"path": path}


def group_job(normal: str, integrator: str, precision: str, plan: dict, specimen: dict, settled: str) -> list:
    """A job (its own process): every dt fraction of one (law, integrator, precision); the rows
    with the collapse's final state (`_x`, `_height`, `_runout`) for the comparison across groups."""
    from .simulation import init_taichi

    sp = _specimen_from(specimen)
    init_taichi("cpu", precision)
    with np.load(settled) as z:
        start = dict(z)
    imp = _Problem(_impact_scene(normal, integrator, precision, sp), sp)
    col = _Problem(_column_scene(normal, integrator, precision, sp=sp), sp)
    coll = _Collapse(_collapse_scene(normal, integrator, precision, plan["count"], sp), start, plan["duration"], sp)
    own, hertz = impact_theory(normal, sp=sp), impact_theory(normal, hertz=True, sp=sp)
    crit = coll.crit  # one dt for all three: the damped estimate the paper's scenes get
    rows = []
    for frac in plan["fractions"]:
        dt = frac * crit
        r = run_impact(imp, dt, own["time"])
        cr = run_column(col, dt, normal)
        cl = coll.run(dt)
        rows.append({"normal": normal, "integrator": integrator, "precision": precision, "dt_fraction": frac,
                     "dt_s": dt,
                     **{f"impact_{k}_error": abs(r[k] - own[k]) / own[k] for k in ("overlap", "force", "time",
                                                                                  "rebound")},
                     "impact_force_vs_hertz": r["force"] / hertz["force"] - 1.0,
                     "column_overlap_error": cr["column_error"], "column_wall_s": cr["step_wall_s"],
                     "_x": cl["x"].tolist(), "_height": cl["height"], "_runout": cl["runout"],
                     "collapse_wall_s": cl["step_wall_s"],
                     "collapse_particle_steps_per_s": cl["n"] * cl["steps"] / max(cl["step_wall_s"], 1e-12),
                     "impact_wall_s": r["step_wall_s"]})
    return rows


def _specimen_from(d: dict) -> Specimen:
    """A Specimen from its JSON form (dataclasses.asdict; lists back to tuples)."""
    shapes = d["shapes"] if isinstance(d["shapes"], dict) else tuple(d["shapes"])
    return Specimen(**{**d, "shapes": shapes, "shape_library": tuple(d["shape_library"])})


def sweep(plan: dict, progress=print, scene: Scene | None = None, workers: int | None = None,
          scheduler: str | None = None, work_dir=None, bar: bool = False) -> list[dict]:
    """Every setting of the plan; rows with COLUMNS. Errors are relative unless named _R (in radii).
    scene: study its material and particle size (`specimen`) instead of the paper's. The settings
    run through the sweep runner (runner.run_jobs: each (law, integrator, precision) its own process,
    on `workers` or a Dask `scheduler`), after one settle per law; their logs and the settled
    states go in work_dir (default a temporary folder)."""
    import dataclasses
    import tempfile

    from .runner import run_jobs

    sp = PAPER if scene is None else specimen(scene)
    spec = dataclasses.asdict(sp)
    with contextlib.ExitStack() as stack:
        work = Path(work_dir) if work_dir else Path(stack.enter_context(tempfile.TemporaryDirectory()))
        work.mkdir(parents=True, exist_ok=True)
        results = {}

        def done(job, outcome):
            if outcome["status"] != "ok":
                raise JobFailed(f"study job {job['name']} {outcome['status']}: {outcome.get('error', '')} "
                                f"(its log: {job['log']})")
            results[job["name"]] = outcome["result"]
            if job["func"].endswith("group_job"):
                def listed(key, fmt=".1e"):
                    return ", ".join(format(r[key], fmt) for r in outcome["result"])

                progress(f"{job['name']}: impact force error {listed('impact_force_error')}; column "
                         f"{listed('column_overlap_error')} (dt {listed('dt_fraction', 'g')} x critical)")

        def job(name, func, **kwargs):
            return {"name": name, "func": f"taichidem.study:{func}", "kwargs": kwargs,
                    "log": str((work / f"{name}.log").resolve())}

        settled = {n: str((work / f"settled_{n}.npz").resolve()) for n in plan["normals"]}
        plan_json = {k: list(v) if isinstance(v, tuple) else v for k, v in plan.items()}
        run_jobs([job(f"settle_{n}", "settle_job", normal=n, count=plan["count"], specimen=spec, path=settled[n])
                  for n in plan["normals"]], done, workers, scheduler, progress=bar, what="settles")
        groups = list(itertools.product(plan["precisions"], plan["normals"], plan["integrators"]))
        run_jobs([job(f"{n}_{i}_{p}", "group_job", normal=n, integrator=i, precision=p, plan=plan_json,
                      specimen=spec, settled=settled[n]) for p, n, i in groups], done, workers, scheduler,
                 progress=bar, what="settings")
    rows = [r for p, n, i in groups for r in results[f"{n}_{i}_{p}"]]
    for r in rows:
        r["_x"] = np.array(r["_x"])
    # the collapse against the finest-dt f64 run of the same law and integrator
    for normal, integrator in itertools.product(plan["normals"], plan["integrators"]):
        group = [r for r in rows if r["normal"] == normal and r["integrator"] == integrator]
        ref = min((r for r in group if r["precision"] == "f64"), key=lambda r: r["dt_fraction"])
        for r in group:
            r["collapse_height_error"] = abs(r["_height"] - ref["_height"]) / ref["_height"]
            r["collapse_runout_error"] = abs(r["_runout"] - ref["_runout"]) / max(abs(ref["_runout"]), sp.radius)
            r["collapse_position_error_R"] = (float(np.sqrt(np.mean(np.sum((r["_x"] - ref["_x"]) ** 2, axis=1))))
                                              / sp.radius)
    for r in rows:
        for k in ("_x", "_height", "_runout"):
            r.pop(k)
    return rows


def pareto(points) -> list[int]:
    """Indices of the points (cost, error) that no other point beats on both."""
    idx = []
    for i, (c, e) in enumerate(points):
        if not any((c2 <= c and e2 <= e) and (c2 < c or e2 < e) for c2, e2 in points):
            idx.append(i)
    return idx


def write(rows, out_dir) -> dict:
    """accuracy.csv, accuracy.md, accuracy.png in out_dir; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "accuracy.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    md = markdown(rows)
    (out / "accuracy.md").write_text(md)
    chart(rows, out / "accuracy.png")
    return {"csv": out / "accuracy.csv", "md": out / "accuracy.md", "png": out / "accuracy.png"}


def markdown(rows) -> str:
    head = ("| law | integrator | precision | dt / critical | dt (s) | impact: overlap, force, time, rebound error | "
            "force vs Hertz | column overlap error | collapse: height, runout error | positions (R) | "
            "collapse wall (s) |")
    lines = [head, "|" + " --- |" * 11]
    for r in rows:
        lines.append(f"| {r['normal']} | {r['integrator']} | {r['precision']} | {r['dt_fraction']:g} | "
                     f"{r['dt_s']:.2e} | "
                     f"{r['impact_overlap_error']:.1e}, {r['impact_force_error']:.1e}, {r['impact_time_error']:.1e}, "
                     f"{r['impact_rebound_error']:.1e} | {r['impact_force_vs_hertz']:+.3f} | "
                     f"{r['column_overlap_error']:.1e} | {r['collapse_height_error']:.1e}, "
                     f"{r['collapse_runout_error']:.1e} | {r['collapse_position_error_R']:.2f} | "
                     f"{r['collapse_wall_s']:.2f} |")
    return "\n".join(lines) + "\n"


def chart(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    # (the collapse is not charted: it is chaotic, so its errors do not fall with dt; see the table)
    panels = [("impact_wall_s", "impact_force_error",
               "two-body impact: peak force error against the law's exact solution"),
              ("column_wall_s", "column_overlap_error", "resting column: overlap error against the law's statics")]
    for ax, (cx, ey, title) in zip(axes, panels):
        keep = [r for r in rows if r[ey] > 0]
        pts = [(r[cx], r[ey]) for r in keep]
        for r, (c, e) in zip(keep, pts):
            ax.scatter(c, e, s=18, marker="o" if r["precision"] == "f64" else "x",
                       color={"paper": "#c01a1a", "hertz": "#1a4dd8", "linear": "#2a9d3a"}[r["normal"]])
        front = sorted((pts[i] for i in pareto(pts)))
        ax.plot([p[0] for p in front], [p[1] for p in front], "k--", lw=0.8, label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("relative error")
        ax.set_title(title, fontsize=9)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], ls="", marker="o", color=c, label=n) for n, c in
               (("paper", "#c01a1a"), ("hertz", "#1a4dd8"), ("linear", "#2a9d3a"))]
    handles += [Line2D([], [], ls="", marker="o", color="k", label="f64"),
                Line2D([], [], ls="", marker="x", color="k", label="f32"),
                Line2D([], [], ls="--", color="k", label="Pareto front")]
    axes[1].legend(handles=handles, fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
