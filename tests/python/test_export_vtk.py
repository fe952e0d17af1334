"""VTK's vtkGLTFReader (skinning and morphing applied by VTK itself) against riggs' own
skinning (`riggs export --dump-skinned`): on the shared glTF assets' re-exports and on a
Gaussian-only rig's proxy mesh. The rig made by `riggs rig` is checked in
test_export_rigged.py with the same helper."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import three_skin
from test_export_gltf import ASSETS, diagonal, export, write_gaussian_rig


def vtk_skinned_points(glb, times) -> np.ndarray:
    """Vertices of every triangle primitive as VTK deforms them at `times`, (T, V, 3);
    point primitives (splats) are left out."""
    vtk = pytest.importorskip("vtk", reason="vtk missing: run `bash tools/setup.sh`")
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkGLTFReader()
    reader.SetFileName(str(glb))
    reader.UpdateInformation()
    if reader.GetNumberOfAnimations() > 0:
        reader.EnableAnimation(0)
    reader.ApplyDeformationsToGeometryOn()
    reader.UpdateInformation()
    out = []
    for t in times:
        reader.UpdateTimeStep(float(t))
        it = reader.GetOutput().NewIterator()
        it.InitTraversal()
        pts = []
        while not it.IsDoneWithTraversal():
            ds = it.GetCurrentDataObject()
            if ds.GetNumberOfPolys() > 0:
                pts.append(vtk_to_numpy(ds.GetPoints().GetData()).astype(np.float64))
            it.GoToNextItem()
        assert pts, f"VTK found no triangle mesh in {glb}"
        out.append(np.concatenate(pts))
    return np.stack(out)


def assert_vtk_matches(glb, dump, what):
    theirs = vtk_skinned_points(glb, dump["times"])
    ours = dump["mesh"]
    assert theirs.shape == ours.shape, f"{what}: VTK {theirs.shape} vs riggs {ours.shape}"
    d = diagonal(ours)
    err = np.linalg.norm(theirs - ours, axis=-1).max()
    assert err <= 1e-4 * d, f"{what}: VTK vs riggs skinning differ by {err / d:.2e} of the diagonal"


@pytest.mark.parametrize("name", ASSETS)
def test_vtk_matches_riggs_on_shared_reexports(shared, tmp_path, name):
    src = shared / "data" / "gltf" / name
    probe = three_skin(src, [0.0], tmp_path / "probe.json")
    duration = probe["clip"]["duration"] if probe["clip"] else 0.0
    times = [float(t) for t in np.linspace(0.0, duration, 4)]
    _, dump = export(src, tmp_path / "a", times=times)
    assert_vtk_matches(tmp_path / "a.glb", dump, name)


def test_vtk_matches_riggs_on_a_gaussian_rig_proxy_mesh(tmp_path):
    write_gaussian_rig(tmp_path / "rig")
    times = [0.0, 0.4, 0.75, 1.0]
    report, dump = export(tmp_path / "rig", tmp_path / "g", "--splats", "none", times=times)
    assert report["vertices"] > 0 and report["triangles"] > 0
    assert_vtk_matches(tmp_path / "g.glb", dump, "Gaussian rig proxy")
