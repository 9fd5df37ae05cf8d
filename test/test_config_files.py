"""Every loader of the project's YAML files refuses a bad file with GeometryError naming the file and the
field, and never raises anything else (issue 12 §2)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from hostile_files import CALIBRATED, ROOT, write_hostile_geometries
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.model.as_built import load_as_built
from hexapod_ros.core.model.calibrated_model import load_calibrated
from hexapod_ros.core.model.geometry import load_geometry
from hexapod_ros.nodes.common import load_model

LOADERS = {"load_geometry": load_geometry, "load_calibrated": load_calibrated, "load_model": lambda p: load_model(str(p)),
           "load_as_built": load_as_built}


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_hostile_geometries(tmp_path_factory.mktemp("hostile"))


@pytest.mark.parametrize("loader", sorted(LOADERS))
def test_every_hostile_file_is_a_geometry_error_naming_the_file(hostile: dict[str, Path], loader: str) -> None:
    calibration_only = {"offset_word", "metrology_list", "calibration_list"}  # sections a bare geometry does not read
    for name, path in hostile.items():
        if loader == "load_geometry" and name in calibration_only:
            load_geometry(path)
            continue
        with pytest.raises(GeometryError) as err:
            LOADERS[loader](path)
        assert str(path) in str(err.value) or path.name in str(err.value), (name, str(err.value))


def test_the_messages_name_the_field_and_the_value(hostile: dict[str, Path]) -> None:
    def why(name: str) -> str:
        with pytest.raises(GeometryError) as err:
            load_calibrated(hostile[name])
        return str(err.value)

    assert "actuator_corrections.offset.leg_1" in why("offset_word") and "'abc'" in why("offset_word")
    assert "metrology: expected a mapping" in why("metrology_list")
    assert "calibration: expected a mapping" in why("calibration_list")
    assert "not UTF-8" in why("binary")
    assert "directory" in why("directory")
    assert "nested too deeply" in why("deep_nesting") or "not valid YAML" in why("deep_nesting")


JUNK = st.one_of(st.none(), st.booleans(), st.text(max_size=5), st.lists(st.integers(), max_size=3),
                 st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
                 st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30))


def _leaves(obj: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [path] if path else []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _leaves(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _leaves(v, (*path, i))
    return out


def _replace(obj: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(obj, dict):
        return {k: (_replace(v, rest, value) if k == head else v) for k, v in obj.items()}
    return [(_replace(v, rest, value) if i == head else v) for i, v in enumerate(obj)]


CAL_DATA = yaml.safe_load(CALIBRATED.read_text(encoding="utf-8"))
AS_BUILT = ROOT / "config" / "as_built_sim.yaml"
AS_BUILT_DATA = yaml.safe_load(AS_BUILT.read_text(encoding="utf-8"))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_any_node_of_a_valid_file_replaced_by_junk_is_refused_or_loaded_never_a_crash(tmp_path: Path, data: Any) -> None:
    for base, loader, name in ((CAL_DATA, load_calibrated, "cal.yaml"), (AS_BUILT_DATA, load_as_built, "asb.yaml")):
        where = data.draw(st.sampled_from(_leaves(base)))
        junk = data.draw(JUNK)
        f = tmp_path / name
        f.write_text(yaml.safe_dump(_replace(base, where, junk)), encoding="utf-8")
        if loader is load_as_built:
            try:
                load_as_built(f, geometry_dir=ROOT / "config")
            except GeometryError:
                pass
        else:
            try:
                load_calibrated(f)
            except GeometryError:
                pass
