"""`shapeuq show shape ID --out FILE.png` renders a heart with an observation's points."""

from shapeuq.runners.cli import main


def test_show_shape_with_observation(tmp_path):
    out = tmp_path / "heart.png"
    assert main(["show", "shape", "test-0", "--out", str(out), "--scenario", "lv_only", "--param", "n=40",
                 "--param", 'normals="oracle"']) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20000
