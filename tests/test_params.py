"""Node parameter schemas: checks, types, the shipped params file and the README tables."""

from pathlib import Path

import pytest
import yaml

from annvs.paramdocs import all_schemas, markdown_table, params_yaml, readme_with_tables
from annvs_msgs_py.params import Param, ParameterError, defaults, validate_all

ROOT = Path(__file__).resolve().parents[1]


def test_values_are_coerced_and_checked_naming_the_parameter():
    gain = Param("gain", 2.0, "gain", 0.0, 100.0, lambda v: v > 0, "0 < value <= 100")
    assert gain.validate(5) == 5.0 and isinstance(gain.validate(5), float)
    for bad, why in (("abc", "type float"), (-1.0, "0 < value <= 100"),
                     (0.0, "0 < value <= 100"), (float("nan"), "0 < value"), ([1.0], "single")):
        with pytest.raises(ParameterError, match=f"parameter 'gain' = .*expected .*{why}"):
            gain.validate(bad)
    law = Param("law", "jacobian", "law", choices=("jacobian", "ann"))
    with pytest.raises(ParameterError, match="one of jacobian, ann"):
        law.validate("foo")
    size = Param("imagesize", [1000, 1000], "size", 1, 100_000, lambda v: len(v) == 2)
    assert size.validate([640, 480]) == [640, 480]
    with pytest.raises(ParameterError, match="type int"):
        size.validate([640.5, 480.0])
    with pytest.raises(ParameterError):
        size.validate([0, 480])


def test_every_default_is_valid_and_structural_ones_are_read_only():
    schemas = all_schemas()
    for schema in schemas.values():
        validate_all(schema, defaults(schema))
    live = {node: {p.name for p in s if p.live} for node, s in schemas.items()}
    assert live["annvs_controller"] >= {"gain", "adaptive_gain", "converge_threshold",
                                        "max_joint_velocity", "input_timeout"}
    assert not live["annvs_controller"] & {"law", "model_path", "lifecycle"}
    assert live["annvs_camera"] >= {"noise_sigma", "target_motion", "target_speed"}
    assert not live["annvs_camera"] & {"rate", "image_rate", "imagesize"}
    assert not live["annvs_sim"] & {"rate", "publish_rate", "initial_q", "commander"}


def test_shipped_params_file_and_readme_tables_are_the_schemas():
    schemas = all_schemas()
    text = (ROOT / "config" / "annvs.yaml").read_text()
    assert text == params_yaml(schemas), "run python -m annvs.paramdocs"
    loaded = yaml.safe_load(text)
    for node, schema in schemas.items():
        assert loaded[f"/**/{node}"]["ros__parameters"] == defaults(schema)
    readme = (ROOT / "README.md").read_text()
    assert readme_with_tables(readme, schemas) == readme, "run python -m annvs.paramdocs"
    for schema in schemas.values():
        assert markdown_table(schema) in readme
