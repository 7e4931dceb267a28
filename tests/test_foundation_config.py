import dataclasses
import warnings

import pytest

from rbcvision.config import MOVED_KEYS, PipelineConfig, params_from_dict
from rbcvision.errors import RbcVisionError


def test_defaults_round_trip_through_toml(tmp_path):
    cfg = PipelineConfig()
    path = tmp_path / "c.toml"
    path.write_text(cfg.to_toml())
    assert PipelineConfig.from_toml(path) == cfg


def test_overrides_are_applied_and_round_trip(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[clusters]\nlength_factor = 2\nadhering_gap_um = 0.3\n")
    cfg = PipelineConfig.from_toml(path)
    assert cfg.clusters.length_factor == 2.0 and cfg.clusters.adhering_gap_um == 0.3
    assert isinstance(cfg.clusters.length_factor, float)
    again = tmp_path / "d.toml"
    again.write_text(cfg.to_toml())
    assert PipelineConfig.from_toml(again) == cfg


def test_every_stage_table_is_written_with_every_default():
    data = PipelineConfig().to_dict()
    for name, params in data.items():
        stage = getattr(PipelineConfig(), name)
        optional = {f.name for f in dataclasses.fields(stage) if getattr(stage, f.name) is None}
        # a field that moved to another table is written there only
        moved = {key for table, key in MOVED_KEYS if table == name}
        fields = {f.name for f in dataclasses.fields(stage)}
        assert set(params) | optional == fields - moved, name


@pytest.mark.parametrize("old, new", sorted(MOVED_KEYS.items()))
def test_moved_keys_are_read_from_their_old_table_with_a_note(tmp_path, old, new):
    value = 0.25 if old[1] != "flow_pairs" else 50
    path = tmp_path / "c.toml"
    path.write_text(f"[{old[0]}]\n{old[1]} = {value}\n")
    with pytest.warns(FutureWarning, match=rf"\[{old[0]}\] {old[1]} is now "
                                           rf"\[{new[0]}\] {new[1]}") as rec:
        cfg = PipelineConfig.from_toml(path)
    assert len(rec) == 1
    assert getattr(getattr(cfg, new[0]), new[1]) == value
    assert cfg == PipelineConfig.from_dict({new[0]: {new[1]: value}})
    path.write_text(cfg.to_toml())          # written in the new table: read without a note
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert PipelineConfig.from_toml(path) == cfg
    path.write_text(f"[{old[0]}]\n{old[1]} = {value}\n[{new[0]}]\n{new[1]} = {value}\n")
    with pytest.raises(RbcVisionError, match="same setting"):
        PipelineConfig.from_toml(path)


def test_config_tables_are_typed():
    import typing

    default = PipelineConfig()
    classes = {f.name: type(getattr(default, f.name)) for f in dataclasses.fields(default)}
    hints = typing.get_type_hints(PipelineConfig,
                                  localns={c.__name__: c for c in classes.values()})
    assert hints == classes      # each table's annotation is its settings class
    with pytest.raises(RbcVisionError, match="config.flow must be a FlowParams"):
        PipelineConfig(flow={"max_fraction": 0.3})


@pytest.mark.parametrize("text, match", [
    ("[clusters]\nlength_factr = 2\n", "unknown key"),
    ("[clustrs]\nlength_factor = 2\n", "unknown table"),
    ("[clusters]\nlength_factor = 'big'\n", "must be a number"),
    ("[clusters\n", "not valid TOML"),
])
def test_bad_config_is_one_clear_error(tmp_path, text, match):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(RbcVisionError, match=match):
        PipelineConfig.from_toml(path)


def test_missing_config_file(tmp_path):
    with pytest.raises(RbcVisionError, match="no such config file"):
        PipelineConfig.from_toml(tmp_path / "nope.toml")


def test_params_from_dict_checks_types():
    @dataclasses.dataclass(frozen=True)
    class P:
        n: int = 3
        flag: bool = False
        name: str = "a"
        limit: float | None = None
        sizes: tuple[int, ...] = (1, 2)

    p = params_from_dict(P, {"n": 4, "flag": True, "limit": 2, "sizes": [3, 4]})
    assert p == P(n=4, flag=True, limit=2.0, sizes=(3, 4))
    for bad in ({"n": 1.5}, {"flag": 1}, {"name": 3}, {"n": True}):
        with pytest.raises(RbcVisionError):
            params_from_dict(P, bad)


def test_a_moved_field_still_set_in_its_old_class_is_used():
    from rbcvision.segment import SegmentParams

    if "max_edge_px" not in {f.name for f in dataclasses.fields(SegmentParams)}:
        pytest.skip("SegmentParams no longer has the quality limits")
    with pytest.warns(FutureWarning, match=r"segment.max_edge_px is now quality.max_edge_px"):
        cfg = PipelineConfig(segment=SegmentParams(max_edge_px=9.0))
    assert cfg.quality.max_edge_px == 9.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")     # defaults: nothing to move, no note
        assert PipelineConfig().quality.max_edge_px == 3.0
