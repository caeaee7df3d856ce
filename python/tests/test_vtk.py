"""`tether simulate --vtk` read back by VTK itself (the `vtk` package, the reader ParaView is
built on), against the run's own `trajectory.csv`.

The reference is `trajectory.csv` of the same run (13 significant digits) and the scenario
file: every `.vtp` of `run.pvd` must parse with `vtkXMLPolyDataReader`; the collection's
times are the samples' times; the two boxes' centres are the bodies' positions; the tether
polyline has the documented point count and runs from the chaser's attachment to the
target's; a dumbbell's point strain is its length change over the natural length.
"""

import math
import os
import tomllib
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from test_package import PAPER, PRINTED_ATOL, PRINTED_RTOL, read_csv, tether

# CI installs vtk and sets TETHER_REQUIRE_VTK=1, so there a missing package fails, not skips.
if os.environ.get("TETHER_REQUIRE_VTK") == "1":
    import vtk
else:
    vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402


def read_polydata(path):
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    assert reader.GetErrorCode() == 0, f"{path}: VTK error {reader.GetErrorCode()}"
    data = reader.GetOutput()
    assert data.GetNumberOfPoints() > 0, f"{path}: no points"
    return data


@pytest.mark.parametrize("model, points", [("dumbbell", 2), ("lumped-mass", 12), ("ancf", 7 * 4 + 1)])
def test_vtk_files_read_back_by_vtk_are_the_trajectory(model, points, tmp_path):
    tether("simulate", PAPER, "--model", model, "--integrator", "rk4", "--t-end", "0.05",
           "--out", tmp_path, "--vtk")
    traj = read_csv(tmp_path / "trajectory.csv")
    scenario = tomllib.loads(PAPER.read_text())
    length = scenario["tether"]["length"]
    a_chaser = np.array(scenario["chaser"]["attachment"])
    a_target = np.array(scenario["target"]["attachment"])

    sets = ET.parse(tmp_path / "vtk" / "run.pvd").getroot().find("Collection").findall("DataSet")
    assert len(sets) == 2 * len(traj["t"])
    for k, t in enumerate(traj["t"]):
        tether_set, bodies_set = sets[2 * k], sets[2 * k + 1]
        assert (tether_set.get("part"), bodies_set.get("part")) == ("0", "1")
        assert float(tether_set.get("timestep")) == t == float(bodies_set.get("timestep"))

        bodies = read_polydata(tmp_path / "vtk" / bodies_set.get("file"))
        assert (bodies.GetNumberOfPoints(), bodies.GetNumberOfPolys()) == (16, 12)
        corners = vtk_to_numpy(bodies.GetPoints().GetData()).reshape(2, 8, 3)
        body = vtk_to_numpy(bodies.GetCellData().GetArray("body"))
        assert list(body) == [0] * 6 + [1] * 6
        centres = corners.mean(axis=1)
        for b, name in [(0, "chaser"), (1, "target")]:
            expected = [traj[f"{name}_{x}"][k] for x in "xyz"]
            np.testing.assert_allclose(centres[b], expected, rtol=PRINTED_RTOL, atol=PRINTED_ATOL)

        line = read_polydata(tmp_path / "vtk" / tether_set.get("file"))
        assert (line.GetNumberOfPoints(), line.GetNumberOfLines()) == (points, 1)
        p = vtk_to_numpy(line.GetPoints().GetData())
        force = vtk_to_numpy(line.GetPointData().GetArray("axial_force"))
        strain = vtk_to_numpy(line.GetPointData().GetArray("strain"))
        assert force.shape == strain.shape == (points,)
        assert np.isfinite(force).all() and np.isfinite(strain).all()

        # Attachments in the world frame: each box's corners c0 + edge vectors give its axes
        # (corner 1, 2, 4 differ from corner 0 along body x, y, z by the full edge).
        def attachment(b, local):
            c = corners[b]
            axes = [(c[1 << i] - c[0]) / np.linalg.norm(c[1 << i] - c[0]) for i in range(3)]
            return centres[b] + sum(local[i] * axes[i] for i in range(3))

        np.testing.assert_allclose(p[0], attachment(0, a_chaser), atol=1e-9)
        np.testing.assert_allclose(p[-1], attachment(1, a_target), atol=1e-9)
        if model == "dumbbell":
            stretched = (math.dist(p[0], p[1]) - length) / length
            np.testing.assert_allclose(strain, [stretched, stretched], rtol=1e-9, atol=1e-13)
