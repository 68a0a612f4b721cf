from __future__ import annotations

from evo_toolkit.data.check import check_data_root
from formats.cameras.encoders import evt3_words, write_raw  # tests/ is on sys.path (conftest)


def test_check_data_recognises_camera_recordings(tmp_path):
    words = evt3_words([1, 2], [0, 1], [5, 9], [1, -1])
    write_raw(tmp_path / "rec.raw", words, "format EVT3;height=4;width=8")
    (tmp_path / "broken.raw").write_bytes(b"% format HISTO3D\n% end\n")
    (tmp_path / "events.txt").write_text("0.1 1 1 1\n")
    report = check_data_root(tmp_path)
    by_name = {s.sequence: s for s in report.sequences}
    assert by_name["rec.raw"].dataset == "camera recording (Prophesee RAW)" and by_name["rec.raw"].ok
    assert "4x8" in by_name["rec.raw"].items[0].detail and "t = 5" in by_name["rec.raw"].items[0].detail
    assert not by_name["broken.raw"].ok and "histo3d" in by_name["broken.raw"].items[0].problem
    assert "--height/--width" in by_name["events.txt"].items[0].detail
    assert "camera recording" in report.to_text()
