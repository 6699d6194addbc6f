"""A user's own controller (examples/pd_controller.py) flies through the public protocol only,
and one of its gains can be tuned by gradients through the rollout."""

import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import hexajax as hj
from hexajax.control import AttitudeController

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from examples.pd_controller import PD  # noqa: E402

V = hj.VehicleParams.default()


def _batch():
    scenarios = []
    for motor in (1, 4):
        base = hj.Scenario.hover(
            V,
            duration=2.0,
            faults=hj.Faults.make([dict(motor=motor, onset=1.0, alpha=0.5)]),
            wind=hj.Wind(turbulence_w20=5.0),
        )
        commands = hj.CommandSchedule(
            np.array([0.0, 0.2]), np.array([[10.0, 0.0, 0.0, 0.0], [10.0, 0.05, -0.05, 0.0]])
        )
        scenarios.append(dataclasses.replace(base, commands=commands))
    return hj.stack(scenarios), jax.random.split(jax.random.PRNGKey(0), 2)


def test_user_controller_follows_the_protocol_and_tunes_by_gradient():
    pd = PD.default()
    assert isinstance(pd, AttitudeController)
    batch, keys = _batch()

    def cost(log_kd):
        controller = PD(dataclasses.replace(pd.gains, k_d=jnp.exp(log_kd)))
        m = hj.simulate_ensemble(V, controller, batch, keys)
        return jnp.mean(m.tracking_cost_deg2s[:, 0])

    value_and_grad = jax.jit(jax.value_and_grad(cost))
    log_kd = jnp.log(jnp.asarray(pd.gains.k_d))
    first, _ = value_and_grad(log_kd)
    for _ in range(5):  # plain gradient descent on log k_d
        value, grad = value_and_grad(log_kd)
        assert np.all(np.isfinite(grad))
        log_kd = log_kd - 0.5 * grad / (jnp.linalg.norm(grad) + 1e-12)
    tuned, _ = value_and_grad(log_kd)
    assert float(tuned) < 0.9 * float(first)
    m = hj.simulate_ensemble(V, PD(dataclasses.replace(pd.gains, k_d=jnp.exp(log_kd))), batch, keys)
    assert not np.any(np.asarray(m.crashed))


ROOT = Path(__file__).resolve().parents[1]


def test_config_reference_is_generated_from_the_declarations():
    """docs/config_reference.md is what ``python -m hexajax.reference`` prints: it cannot drift
    from the declarations (regenerate it after changing a key or a range)."""
    from hexajax import reference

    committed = (ROOT / "docs" / "config_reference.md").read_text(encoding="utf-8")
    stale = "docs/config_reference.md is stale: python -m hexajax.reference > docs/..."
    assert committed == reference.render(), stale


def test_readme_quick_start_is_two_lines_and_its_links_resolve():
    import re

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme.split("## Quick start", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    assert block.splitlines()[1] == "bash scripts/test.sh" and len(block.splitlines()) == 2
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = page.read_text(encoding="utf-8")
        for target in re.findall(r"\]\(([^)#:\s]+)(?:#[^)]*)?\)", text):
            assert (page.parent / target).exists(), f"{page.name}: broken link {target}"
