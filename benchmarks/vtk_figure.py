"""docs/vtk.png: a frame of the paper's Case2 as ParaView shows the VTK series, drawn by VTK itself
(pyvista) from the files a run wrote: above, a disc per particle scaled by its radius and coloured
by its layer (ParaView's Glyph filter); below, the force chains, a tube per contact whose radius and
colour follow its normal force (ParaView's Tube filter), over the particles in grey.

    pip install pyvista          # not a taichidem dependency; it brings the vtk wheel
    python benchmarks/vtk_figure.py [--run DIR] [--frame K] [--png docs/vtk.png]

--run: a run folder holding series.pvd (default outputs/case2_clusters_vtk); when it has none,
Case2 runs there first with VTK on and rendering off (`taichidem run scenes/case2_clusters.toml
--vtk --no-render`, a few minutes). --frame: the frame to draw (default the last: the mass at
rest). Needs no display: pyvista draws offscreen (on a machine without X, run it under
`xvfb-run -a` if VTK's offscreen fallback is missing).
"""
import argparse
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def frames(run: Path) -> list:
    """series.pvd's frames: [(time, {part name: path})]."""
    out = {}
    for ds in ET.parse(run / "series.pvd").getroot().iter("DataSet"):
        out.setdefault(float(ds.get("timestep")), {})[ds.get("name")] = run / ds.get("file")
    return list(out.items())


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--run", default=str(ROOT / "outputs" / "case2_clusters_vtk"))
    p.add_argument("--frame", type=int, default=-1)
    p.add_argument("--png", default=str(ROOT / "docs" / "vtk.png"))
    a = p.parse_args()
    run = Path(a.run)
    if not (run / "series.pvd").exists():
        subprocess.run([sys.executable, "-m", "taichidem", "run", str(ROOT / "scenes" / "case2_clusters.toml"),
                        "--vtk", "--no-render", "--out", str(run)], check=True)
    import pyvista as pv
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    t, part = frames(run)[a.frame]
    grains = pv.read(part["particles"])
    contacts = pv.read(part["contacts"])
    walls = pv.read(part["walls"])
    discs = grains.glyph(scale="radius", orient=False, geom=pv.Disc(inner=0.0, outer=1.0, c_res=24))
    # force chains: the contacts (not the bonds inside the clusters) in compression, each line with
    # the force at both its points (its own two: the cell data moved to the points is exact)
    fn = contacts.cell_data["normal_force"]
    sel = np.flatnonzero((contacts.cell_data["bonded"] == 0) & (fn > 0))
    ab = contacts.cell_connectivity.reshape(-1, 2)[sel]
    chains = pv.PolyData(contacts.points, lines=np.hstack([np.full((len(sel), 1), 2), ab]).ravel())
    chains.point_data["normal_force"] = np.zeros(contacts.n_points)
    chains.point_data["normal_force"][ab.ravel()] = np.repeat(fn[sel], 2)
    R = float(grains.point_data["radius"].mean())
    tubes = chains.tube(radius=0.12 * R, scalars="normal_force", radius_factor=7.0, n_sides=12)

    # the camera: the middle of the mass, where the chains are (the grains that rolled on are outside)
    x = grains.points[:, 0]
    xc, half = float(np.median(x)), 0.55 * float(np.percentile(x, 90) - np.percentile(x, 10))
    x0, x1 = xc - half, xc + half
    y0, y1 = -3 * R, float(np.percentile(grains.points[:, 1], 99.8)) + 3 * R
    W = 1600
    h = int(W * (y1 - y0) / (x1 - x0)) + 40  # a panel's height, px: the view and its title
    pl = pv.Plotter(shape=(2, 1), off_screen=True, window_size=(W, 2 * h), border=False)
    layers = ListedColormap(colormaps["tab10"].colors[:int(grains.point_data["layer"].max()) + 1])
    forces = ListedColormap(colormaps["inferno_r"](np.linspace(0.2, 1.0, 256)))
    bar = {"vertical": True, "position_x": 0.93, "position_y": 0.1, "width": 0.03, "height": 0.75,
           "title_font_size": 14, "label_font_size": 12, "color": "black"}
    for row in (0, 1):
        pl.subplot(row, 0)
        pl.set_background("white")
        pl.add_mesh(walls, color="black", line_width=3, lighting=False)
        if row == 0:
            pl.add_mesh(discs, scalars="layer", cmap=layers, clim=(-0.5, layers.N - 0.5), n_colors=layers.N,
                        lighting=False, annotations={k: str(k) for k in range(layers.N)},
                        scalar_bar_args={**bar, "title": "layer", "n_labels": 0})
            pl.add_text(f"Case2 at rest, t = {t:.2f} s: Glyph (a disc per particle, scaled by radius), "
                        f"coloured by layer (the bands of the initial state)", font_size=10, color="black")
        else:
            pl.add_mesh(discs, color="#dcdcdc", lighting=False)
            pl.add_mesh(tubes, scalars="normal_force", cmap=forces, clim=(0.0, float(fn.max())),
                        scalar_bar_args={**bar, "title": "normal force (N)", "n_labels": 4, "fmt": "%.3f"})
            pl.add_text(f"force chains: Tube on the {len(sel)} contacts in compression, radius and colour by "
                        f"normal force (bonds inside the clusters not drawn)", font_size=10, color="black")
        pl.view_xy()
        pl.enable_parallel_projection()
        pl.camera.focal_point = (xc + 0.08 * (x1 - x0), 0.5 * (y0 + y1) + 0.04 * (y1 - y0), 0.0)
        pl.camera.position = (xc + 0.08 * (x1 - x0), 0.5 * (y0 + y1) + 0.04 * (y1 - y0), 1.0)
        pl.camera.parallel_scale = 0.5 * h / W * (x1 - x0) * 1.12
    Path(a.png).parent.mkdir(parents=True, exist_ok=True)
    pl.screenshot(a.png)
    print(f"written {a.png}: frame at t = {t:.4f} s of {run / 'series.pvd'}, {grains.n_points} particles, "
          f"{len(sel)} contacts in compression (max {fn.max():.3g} N)")


if __name__ == "__main__":
    main()
