from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch

from data.fixtures import write_dsec_sequence, write_png16_rgb
from evo_toolkit.formats import dsec
from evo_toolkit.utils.errors import DataFormatError


class TestFlowPng:
    def test_feature_decode_known_pixels(self, tmp_path):
        img = np.zeros((2, 3, 3), np.uint16)
        img[0, 0] = (2**15 + 128, 2**15 - 64, 1)  # u=1, v=-0.5, valid
        img[0, 1] = (2**15 + 1, 2**15, 1)  # u=1/128
        img[1, 2] = (2**15 + 500, 2**15 + 500, 0)  # invalid: decodes to 0
        img[1, 0] = (65535, 0, 1)  # range ends: 255.9921875, -256
        p = tmp_path / "f.png"
        write_png16_rgb(p, img)
        flow, valid = dsec.read_flow_png(p)
        assert flow.shape == (2, 2, 3) and flow.dtype == np.float32 and valid.dtype == bool
        assert flow[:, 0, 0].tolist() == [1.0, -0.5]
        assert flow[:, 0, 1].tolist() == [1 / 128, 0.0]
        assert flow[:, 1, 2].tolist() == [0.0, 0.0] and not valid[1, 2]
        assert flow[:, 1, 0].tolist() == [255.9921875, -256.0]
        assert valid.tolist() == [[True, True, False], [True, False, False]]

    def test_feature_roundtrip_fixture(self, tmp_path):
        w = write_dsec_sequence(tmp_path, num_flows=2)
        for k, p in enumerate(sorted(w.paths["flow_dir"].glob("*.png"))):
            flow, valid = dsec.read_flow_png(p)
            np.testing.assert_array_equal(flow, w["flow"][k])
            np.testing.assert_array_equal(valid, w["valid"][k])

    def test_feature_write_read_roundtrip(self, tmp_path):
        g = torch.Generator().manual_seed(0)
        flow = torch.round(torch.randn(2, 5, 7, generator=g) * 30 * 128) / 128
        valid = torch.rand(5, 7, generator=g) > 0.3
        p = dsec.write_flow_png(tmp_path / "a.png", flow, valid)
        f2, v2 = dsec.read_flow_png(p)
        np.testing.assert_array_equal(v2, valid.numpy())
        np.testing.assert_array_equal(f2, np.where(valid.numpy(), flow.numpy(), 0))

    def test_feature_rgb_order_on_disk(self, tmp_path):
        # channel 0 of the array is the file's RED channel (imageio order); cv2 sees it as index 2
        p = dsec.write_flow_png(tmp_path / "a.png", np.stack([np.ones((1, 1)), np.zeros((1, 1))]), None)
        import cv2
        bgr = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        assert bgr[0, 0].tolist() == [0, 2**15, 2**15 + 128]

    def test_exception(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            dsec.read_flow_png(tmp_path / "none.png")
        import cv2
        cv2.imwrite(str(tmp_path / "u8.png"), np.zeros((2, 2, 3), np.uint8))
        with pytest.raises(DataFormatError, match="u8.png"):
            dsec.read_flow_png(tmp_path / "u8.png")
        (tmp_path / "trunc.png").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
        with pytest.raises(DataFormatError, match="trunc.png"):
            dsec.read_flow_png(tmp_path / "trunc.png")
        with pytest.raises(DataFormatError, match="exceeds"):
            dsec.write_flow_png(tmp_path / "big.png", np.full((2, 2, 2), 300.0), None)
        with pytest.raises(DataFormatError, match="shape"):
            dsec.write_flow_png(tmp_path / "bad.png", np.zeros((3, 2, 2)), None)
        assert not (tmp_path / "big.png").exists()


class TestSubmission:
    def test_feature_layout_and_encoding(self, tmp_path):
        flow = np.zeros((2, 480, 640), np.float32)
        flow[0, 10, 20] = 3.25
        flow[1, 0, 0] = -300.0  # clipped to -256 (server needs a file)
        p = dsec.write_submission(tmp_path / "submission", "thun_01_a", 42, flow)
        assert p == tmp_path / "submission" / "thun_01_a" / "000042.png"
        from evo_toolkit.formats.png16 import read_png16
        rgb = read_png16(p, "rgb")
        assert rgb.shape == (480, 640, 3) and (rgb[..., 2] == 0).all()
        assert rgb[10, 20, 0] == 2**15 + 416 and rgb[0, 0, 1] == 0

    def test_exception(self, tmp_path):
        with pytest.raises(DataFormatError, match="expected"):
            dsec.write_submission(tmp_path, "thun_01_a", 0, np.zeros((2, 48, 64)))
        with pytest.raises(ValueError):
            dsec.submission_path(tmp_path, "s", -1)


class TestRectifyMap:
    def test_feature(self, tmp_path):
        w = write_dsec_sequence(tmp_path, num_flows=1)
        m = dsec.read_rectify_map(w.paths["rectify_map"])
        assert m.dtype == np.float32 and m.shape == (24, 32, 2)
        np.testing.assert_array_equal(m, w["rectify_map"])
        p = dsec.write_rectify_map(tmp_path / "r.h5", m)
        np.testing.assert_array_equal(dsec.read_rectify_map(p), m)

    def test_exception(self, tmp_path):
        with h5py.File(tmp_path / "wrong.h5", "w") as f:
            f.create_dataset("rectify_maps", data=np.zeros((2, 2, 2), np.float32))
        with pytest.raises(DataFormatError, match="missing dataset 'rectify_map'"):
            dsec.read_rectify_map(tmp_path / "wrong.h5")
        with h5py.File(tmp_path / "shape.h5", "w") as f:
            f.create_dataset("rectify_map", data=np.zeros((2, 2, 3), np.float32))
        with pytest.raises(DataFormatError, match="shape"):
            dsec.read_rectify_map(tmp_path / "shape.h5")
        with h5py.File(tmp_path / "dtype.h5", "w") as f:
            f.create_dataset("rectify_map", data=np.zeros((2, 2, 2), np.int32))
        with pytest.raises(DataFormatError, match="dtype"):
            dsec.read_rectify_map(tmp_path / "dtype.h5")
        w = write_dsec_sequence(tmp_path / "t", num_flows=1)
        data = w.paths["rectify_map"].read_bytes()
        (tmp_path / "trunc.h5").write_bytes(data[: len(data) // 3])
        with pytest.raises(DataFormatError, match="trunc.h5"):
            dsec.read_rectify_map(tmp_path / "trunc.h5")


class TestCamToCam:
    def test_feature(self, tmp_path):
        w = write_dsec_sequence(tmp_path, num_flows=1)
        c = dsec.read_cam_to_cam(w.paths["cam_to_cam"])
        k = dsec.rectified_intrinsics(c)
        assert k.dtype == np.float32
        np.testing.assert_allclose(k, w["cam_to_cam"]["intrinsics"]["camRect0"]["camera_matrix"], rtol=1e-6)
        np.testing.assert_allclose(dsec.rectified_intrinsics(c, "camRect3"),
                                   w["cam_to_cam"]["intrinsics"]["camRect3"]["camera_matrix"], rtol=1e-6)
        p = dsec.write_cam_to_cam(tmp_path / "c.yaml", c)
        assert dsec.read_cam_to_cam(p) == c

    def test_exception(self, tmp_path):
        (tmp_path / "a.yaml").write_text("intrinsics: [1, 2\n")
        with pytest.raises(DataFormatError, match="a.yaml"):
            dsec.read_cam_to_cam(tmp_path / "a.yaml")
        (tmp_path / "b.yaml").write_text("extrinsics: {}\n")
        with pytest.raises(DataFormatError, match="intrinsics"):
            dsec.read_cam_to_cam(tmp_path / "b.yaml")
        with pytest.raises(DataFormatError, match="camRect0"):
            dsec.rectified_intrinsics({"intrinsics": {"camRect0": {"camera_matrix": [1, 2, 3]}}})


class TestTimestamps:
    def test_feature_train_and_test(self, tmp_path):
        w = write_dsec_sequence(tmp_path, num_flows=3)
        ts = dsec.read_flow_timestamps(w.paths["flow_timestamps"])
        assert len(ts) == 3 and ts.file_index is None and ts.from_us.dtype == np.int64
        np.testing.assert_array_equal(ts.from_us, w["from_us"])
        np.testing.assert_array_equal(ts.to_us, w["to_us"])
        wt = write_dsec_sequence(tmp_path, "thun_01_a", split="test", num_flows=2, layout="eraft")
        tt = dsec.read_flow_timestamps(wt.paths["flow_timestamps"])
        np.testing.assert_array_equal(tt.file_index, wt["file_index"])
        img = dsec.read_image_timestamps(wt.paths["sequence"] / "image_timestamps.txt")
        np.testing.assert_array_equal(img, wt["image_timestamps"])

    def test_feature_roundtrip_and_header_variants(self, tmp_path):
        p = dsec.write_flow_timestamps(tmp_path / "a.csv", [10, 20], [110, 120], [3, 4])
        assert p.read_text().startswith("# from_timestamp_us, to_timestamp_us, file_index\n")
        t = dsec.read_flow_timestamps(p)
        assert t.from_us.tolist() == [10, 20] and t.file_index.tolist() == [3, 4]
        (tmp_path / "b.txt").write_text("from_timestamp_us,to_timestamp_us\n5,9\n")  # header without '#'
        assert dsec.read_flow_timestamps(tmp_path / "b.txt").to_us.tolist() == [9]
        p2 = dsec.write_image_timestamps(tmp_path / "i.txt", np.array([1, 2, 3]))
        assert dsec.read_image_timestamps(p2).tolist() == [1, 2, 3]

    def test_exception(self, tmp_path):
        (tmp_path / "a.txt").write_text("# h\n1, 2\n3, x\n")
        with pytest.raises(DataFormatError, match="a.txt:3"):
            dsec.read_flow_timestamps(tmp_path / "a.txt")
        (tmp_path / "b.txt").write_text("1, 2\n3, 4, 5\n")
        with pytest.raises(DataFormatError, match="columns"):
            dsec.read_flow_timestamps(tmp_path / "b.txt")
        (tmp_path / "c.txt").write_text("5, 2\n")
        with pytest.raises(DataFormatError, match="to_timestamp_us <= from"):
            dsec.read_flow_timestamps(tmp_path / "c.txt")
        (tmp_path / "d.txt").write_text("1\n2\n3\n")
        with pytest.raises(DataFormatError, match="expected 2"):
            dsec.read_flow_timestamps(tmp_path / "d.txt")
        (tmp_path / "e.txt").write_text("3\n1\n")
        with pytest.raises(DataFormatError, match="decrease"):
            dsec.read_image_timestamps(tmp_path / "e.txt")


def test_disparity_png(tmp_path):
    import cv2
    img = np.array([[0, 256], [512 + 128, 65535]], np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), img)
    d, v = dsec.read_disparity_png(tmp_path / "d.png")
    assert d.tolist() == [[0.0, 1.0], [2.5, 65535 / 256]] and v.tolist() == [[False, True], [True, True]]
