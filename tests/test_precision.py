"""einexus.train.precision: what the training steps' autocast contexts do."""

import pytest
import torch

from einexus.errors import EinexusError
from einexus.names import EXTRACTORS
from einexus.train import precision
from einexus.train.precision import PRECISIONS, autocast, bfloat16_warning, precision_for


def test_bfloat16_lowers_a_convolution_and_float32_leaves_it() -> None:
    conv = torch.nn.Conv2d(2, 3, 3)
    x = torch.rand(1, 2, 8, 8)
    with autocast("bfloat16"):
        assert conv(x).dtype == torch.bfloat16
    with autocast("float32"):
        assert conv(x).dtype == torch.float32
    assert conv.weight.dtype == torch.float32


def test_an_unknown_precision_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="float16"):
        autocast("float16")


def test_one_precision_for_all_or_one_per_extractor() -> None:
    assert precision_for("bfloat16", "disk") == "bfloat16"
    per_extractor = {"silk": "bfloat16", "disk": "bfloat16"}
    assert precision_for(per_extractor, "disk") == "bfloat16"
    assert precision_for(per_extractor, "superpoint") == "float32"  # not listed: float32
    with pytest.raises(EinexusError, match="lfd.precision: 'half' for disk"):
        precision_for({"disk": "half"}, "disk")


def test_the_schema_takes_one_precision_or_one_per_extractor() -> None:
    from conftest import ROOT

    from einexus.config import load_schema

    schema = load_schema(ROOT / "workflow/schemas/config.schema.yaml")
    assert tuple(schema["definitions"]["precision"]["enum"]) == PRECISIONS
    per_extractor = schema["properties"]["lfd"]["properties"]["precision"]["oneOf"][1]["properties"]
    assert tuple(per_extractor) == EXTRACTORS


def test_bfloat16_on_a_cpu_that_emulates_it_is_warned_about(monkeypatch) -> None:
    monkeypatch.setattr(precision, "native_bfloat16", lambda: False)
    line = bfloat16_warning("bfloat16", "silk")
    assert line is not None and "lfd.precision bfloat16 for silk" in line and "slower" in line
    assert bfloat16_warning("float32", "silk") is None
    monkeypatch.setattr(precision, "native_bfloat16", lambda: True)
    assert bfloat16_warning("bfloat16", "silk") is None


def test_native_bfloat16_follows_torchs_cpu_probes(monkeypatch) -> None:
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True, raising=False)
    assert precision.native_bfloat16()
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    assert not precision.native_bfloat16()
