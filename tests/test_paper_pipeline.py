"""pipelines/paper/run.py: the plan of virtual recordings covers the paper."""

import importlib.util
from pathlib import Path

import pytest

from rbcvision.synth.config import TABLE1_V_MEAN_MM_S, SynthConfig

RUN = Path(__file__).resolve().parents[1] / "pipelines" / "paper" / "run.py"


@pytest.fixture(scope="module")
def run_module():
    spec = importlib.util.spec_from_file_location("paper_run", RUN)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("quick", [True, False])
def test_every_condition_of_table1_at_every_position(run_module, quick):
    configs = run_module.recording_configs(quick=quick)
    seen = {(c["recording"]["solution"], c["recording"]["dp_mbar"],
             c["recording"]["position_mm"]) for c in configs}
    assert seen == {(s, dp, p) for (s, dp) in TABLE1_V_MEAN_MM_S for p in (0, 1, 2, 10)}
    names = [run_module.name_of(c) for c in configs]
    assert len(set(names)) == len(names)
    for c in configs:
        cfg = SynthConfig.from_dict(c)  # every plan entry is a valid synth config
        assert cfg.train.shapes == ("parametric" if quick else "simulator")
        # the paper's frame rates: 300 fps at 1000 mbar, 30 fps below
        assert cfg.recording.frame_rate == (300.0 if cfg.recording.dp_mbar == 1000 else 30.0)
