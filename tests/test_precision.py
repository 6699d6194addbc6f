"""The default float32 rollout agrees with float64 (the suite itself runs in float64)."""

import json
import subprocess
import sys

import jax
import numpy as np

import hexajax as hj

SCRIPT = """
import json, jax, numpy as np, hexajax as hj
v = hj.VehicleParams.default()
scenario = hj.Scenario.paper(v, duration=15.0, wind=False)
traj = hj.simulate(v, hj.TDC.paper(v), scenario, jax.random.PRNGKey(0))
print(json.dumps({"dtype": str(traj.position.dtype),
                  "euler": np.asarray(traj.euler[::100]).tolist(),
                  "roll_rms": np.asarray(traj.metrics.roll_rms_deg).tolist()}))
"""


def test_float32_default_matches_float64():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        capture_output=True,
        text=True,
        check=True,
        env={"JAX_PLATFORMS": "cpu", "PATH": ""},
    )
    f32 = json.loads(out.stdout.strip().splitlines()[-1])
    assert f32["dtype"] == "float32"
    v = hj.VehicleParams.default()
    traj = hj.simulate(
        v, hj.TDC.paper(v), hj.Scenario.paper(v, duration=15.0, wind=False), jax.random.PRNGKey(0)
    )
    assert traj.position.dtype == np.float64
    # 15 s through a fault at 10 s (calm air: the turbulence draws differ between dtypes);
    # measured: 0.0009° at most.
    np.testing.assert_allclose(np.rad2deg(f32["euler"]), np.rad2deg(traj.euler[::100]), atol=5e-3)
    np.testing.assert_allclose(f32["roll_rms"], traj.metrics.roll_rms_deg, rtol=1e-3, atol=1e-4)
