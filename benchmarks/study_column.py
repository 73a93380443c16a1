"""How still the accuracy study's column is when it is measured (study.run_column steps it 0.3 s,
then compares the overlaps with theory; benchmarks/NOTES.md, "The accuracy study"): the kinetic
energy left in the 8 stacked paper spheres (critical damping) at every setting of the full plan
(study.FULL: laws, integrators, precisions, dt as fractions of the collapse scene's estimate).

    python benchmarks/study_column.py
"""
import itertools

from taichidem import builder, study
from taichidem.simulation import init_taichi

if __name__ == "__main__":
    plan = study.FULL
    print("| precision | law | integrator | " + " | ".join(f"{f} x" for f in plan["fractions"]) + " |")
    print("| --- | --- | --- | " + " | ".join("---" for _ in plan["fractions"]) + " |")
    for precision in plan["precisions"]:
        init_taichi("cpu", precision)
        for normal, integrator in itertools.product(plan["normals"], plan["integrators"]):
            col = study._Problem(study._column_scene(normal, integrator, precision))
            sc = study._collapse_scene(normal, integrator, precision, plan["count"])
            crit = builder.critical_dt(sc, builder.build(sc))  # the study's dt: fractions of this
            kes = []
            for frac in plan["fractions"]:
                study.run_column(col, frac * crit, normal)
                kes.append(col.sim.kinetic_energy())
            print(f"| {precision} | {normal} | {integrator} | " + " | ".join(f"{e:.1e}" for e in kes) + " |",
                  flush=True)
