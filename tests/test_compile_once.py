"""A run on the bundled sample compiles each of our kernels for one signature only.

Every further signature of a kernel (int32 against int64, float32 against float64,
a C against an A layout) is a whole compilation more on a fresh install's first
run; the call sites cast to one. Run in a fresh process, so that the kernels hold
only the signatures the run itself asked for (loaded from the cache or compiled).
"""

import json
import subprocess
import sys
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "rbc_30fps_1p39mm_s.tif"

_CHILD = """
import json, sys, warnings
from numba.core.registry import CPUDispatcher
from rbcvision.pipeline import process_video

warnings.simplefilter("ignore")
process_video(sys.argv[1], threads=False)
sigs = {}
for name, mod in list(sys.modules.items()):
    if not name.startswith("rbcvision") or name.startswith("rbcvision.sim"):
        continue
    for attr, obj in vars(mod).items():
        if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == name:
            sigs[f"{name}.{attr}"] = [str(s) for s in obj.signatures]
print(json.dumps(sigs))
"""


def test_each_kernel_the_sample_calls_is_compiled_once():
    out = subprocess.run([sys.executable, "-c", _CHILD, str(SAMPLE)], check=True,
                         capture_output=True, text=True)
    sigs = json.loads(out.stdout.strip().splitlines()[-1])
    called = {k: v for k, v in sigs.items() if v}
    assert len(called) > 20   # the run did call the kernels
    more = {k: v for k, v in called.items() if len(v) > 1}
    assert not more, f"kernels with several signatures (cast at the call site): {more}"
