"""`shapeuq show shape ID --out FILE.png` renders a heart with an observation's points."""

from shapeuq.cli import main


def test_show_shape_with_observation(tmp_path):
    out = tmp_path / "heart.png"
    assert main(["show", "shape", "test-0", "--out", str(out), "--scenario", "lv_only", "--param", "n=40",
                 "--param", 'normals="oracle"']) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20000


def _sphere_heart():
    """(name, vertices, faces) of a toy heart of icospheres: LV r 20 / 28 mm, RV r 15 / 18 mm beside it."""
    import numpy as np
    import trimesh

    out = []
    for name, r, cx in (("lv_endo", 20, 0), ("lv_epi", 28, 0), ("rv_endo", 15, 50), ("rv_epi", 18, 50)):
        m = trimesh.creation.icosphere(subdivisions=3, radius=r)
        out.append((name, np.asarray(m.vertices) + [cx, 0, 0], np.asarray(m.faces)))
    return out


def test_show_shape_from_four_mesh_files_and_from_one_labelled_file(tmp_path, capsys):
    import meshio
    import numpy as np
    import trimesh

    paths = []
    for name, v, f in _sphere_heart():
        paths.append(tmp_path / f"{name}.ply")
        trimesh.Trimesh(v / 10.0, f, process=False).export(paths[-1])  # in cm
    out = tmp_path / "files.png"
    assert main(["show", "shape", *map(str, paths), "--units", "cm", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    named = [f"{p.stem}={p}" for p in reversed(paths)]  # SURFACE=PATH in any order
    assert main(["show", "shape", *named, "--units", "cm", "--out", str(tmp_path / "named.png"),
                 "--scenario", "lv_only", "--param", "n=40"]) == 0

    heart = _sphere_heart()
    off = np.cumsum([0] + [len(v) for _, v, _ in heart])
    v = np.concatenate([v for _, v, _ in heart])
    f = np.concatenate([f + off[s] for s, (_, _, f) in enumerate(heart)])
    lab = np.concatenate([np.full(len(f), s + 1) for s, (_, _, f) in enumerate(heart)])
    labelled = tmp_path / "heart.vtk"
    meshio.write(labelled, meshio.Mesh(v, [("triangle", f)], cell_data={"label": [lab]}))
    out = tmp_path / "labelled.png"
    assert main(["show", "shape", str(labelled), "--labels", "lv_endo=1,lv_epi=2,rv_endo=3,rv_epi=4",
                 "--out", str(out)]) == 0
    assert out.stat().st_size > 20000

    capsys.readouterr()
    assert main(["show", "shape", *map(str, paths), "--out", str(tmp_path / "x.png")]) == 2  # cm read as mm
    assert 'looks like centimetres; pass units="cm"' in capsys.readouterr().err
    assert main(["show", "shape", str(labelled), "--out", str(tmp_path / "x.png")]) == 2
    assert "give the label of each surface" in capsys.readouterr().err
    assert main(["show", "shape", str(tmp_path / "missing.ply"), "--labels", "lv_endo=1",
                 "--out", str(tmp_path / "x.png")]) == 2
    assert "missing.ply" in capsys.readouterr().err
