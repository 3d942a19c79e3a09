"""The TensorRT path without TensorRT: engine file format, version refusal, and how-to-install errors.

No GPU or TensorRT exists on the CI machines, so engine *building* is not exercised here; what is tested is
everything cropline itself decides: the header, the version check, the file name, and the errors.
"""

from __future__ import annotations

import importlib.util

import pytest

from cropline.detect.backends.metadata import ExportMetadata
from cropline.detect.backends.tensorrt_backend import ENGINE_MAGIC, check_engine_version, read_engine_file
from cropline.errors import ConfigError, DependencyError, InputError
from cropline.export.tensorrt import EngineBuildConfig, engine_file_name, write_engine_file

HAS_TRT = importlib.util.find_spec("tensorrt") is not None


def _meta(version: str = "8.5.2.2") -> ExportMetadata:
    return ExportMetadata(model="tia-yolov5n", names=("maize",), strides=(8, 16, 32), input_hw=(640, 640),
                          precision="fp16", versions={"tensorrt": version, "gpu": "Xavier"})


def test_engine_file_round_trip_and_header(tmp_path):
    blob = bytes(range(256)) * 10
    path = write_engine_file(tmp_path / "m.engine", _meta(), blob)
    data = path.read_bytes()
    assert data.startswith(ENGINE_MAGIC) and data.endswith(blob)
    meta, engine = read_engine_file(path)
    assert meta == _meta() and engine == blob


def test_engine_of_another_tensorrt_version_is_refused_clearly(tmp_path):
    meta, _ = read_engine_file(write_engine_file(tmp_path / "m.engine", _meta("8.5.2.2"), b"x"))
    check_engine_version(meta, "8.5.2.2")  # same version: fine
    with pytest.raises(ConfigError) as info:
        check_engine_version(meta, "10.3.0", path=tmp_path / "m.engine")
    text = str(info.value)
    assert "built by TensorRT 8.5.2.2" in text and "has TensorRT 10.3.0" in text and "rebuild" in text
    with pytest.raises(ConfigError, match="no TensorRT version"):
        check_engine_version(_meta().replace(versions={}), "10.3.0")


def test_foreign_and_truncated_engines(tmp_path):
    foreign = tmp_path / "trtexec.engine"
    foreign.write_bytes(b"\x00" * 64)
    with pytest.raises(InputError, match="not a cropline engine"):
        read_engine_file(foreign)
    assert read_engine_file(foreign, allow_foreign=True) == (None, b"\x00" * 64)
    good = write_engine_file(tmp_path / "m.engine", _meta(), b"abc").read_bytes()
    cut = tmp_path / "cut.engine"
    cut.write_bytes(good[:20])
    with pytest.raises(InputError, match="truncated"):
        read_engine_file(cut)


def test_engine_name_records_precision_and_version(tmp_path):
    assert engine_file_name(tmp_path / "tia.onnx", "fp16", "10.3.0").name == "tia.fp16.trt10.3.0.engine"


def test_int8_needs_a_calibration_set():
    with pytest.raises(ConfigError, match="calibration"):
        EngineBuildConfig(precision="int8")
    with pytest.raises(ConfigError, match="unknown precision"):
        EngineBuildConfig(precision="int4")


@pytest.mark.skipif(HAS_TRT, reason="tensorrt is installed here")
def test_without_tensorrt_building_and_loading_say_how_to_get_it(tia_onnx, tmp_path):
    from cropline.detect.backends import load_backend_detector
    from cropline.export.tensorrt import build_engine

    with pytest.raises(DependencyError, match="JetPack") as info:
        build_engine(tia_onnx.path, tmp_path / "x.engine")
    assert info.value.exit_code == 3 and "pip install tensorrt" in str(info.value)
    engine = write_engine_file(tmp_path / "m.engine", _meta(), b"abc")
    with pytest.raises(DependencyError, match="JetPack"):
        load_backend_detector(engine)


def test_fp16_and_dynamic_onnx_are_refused_for_engines(v5_half_onnx, v5_dynamic_onnx, tmp_path):
    from cropline.export.tensorrt import build_engine

    with pytest.raises(InputError, match="FP32 export"):
        build_engine(v5_half_onnx.path, tmp_path / "h.engine")
    with pytest.raises(InputError, match="no static engine"):
        build_engine(v5_dynamic_onnx.path, tmp_path / "d.engine")
