"""The TDC's stable range of B·B̂⁻¹ with the sensor chain's latency and gyro filter in the loop
(scalar pitch loop, hexajax/control/stability.py), printed as the table of docs/physics.md §8.

    python experiments/stability_map.py        # about 2 minutes on 2 CPU cores
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from hexajax.control.stability import stability_edge  # noqa: E402

CHAINS = [
    (0, 0, 0.0),
    (1, 0, 0.0),
    (0, 1, 0.0),
    (1, 1, 0.0),
    (0, 0, 30.0),
    (1, 1, 30.0),
    (2, 2, 30.0),
]
FORMS = [("command", False), ("actuator_model", False), ("actuator_model", True)]


def main():
    print(
        "| form | accel filter | measurement delay [steps] | ESC delay [steps] | gyro low-pass "
        "[Hz] | unstable from B·B̂⁻¹ |"
    )
    print("|---|---|---|---|---|---|")
    for form, accel_filter in FORMS:
        grid = (
            np.round(np.arange(0.05, 3.01, 0.05), 2)
            if form == "command"
            else np.round(np.arange(0.25, 20.01, 0.25), 2)
        )
        for delay, esc, cutoff in CHAINS:
            edge = stability_edge(
                grid,
                delayed_input=form,
                accel_filter=accel_filter,
                measurement_delay=delay,
                actuator_delay=esc,
                gyro_cutoff_hz=cutoff,
            )
            print(
                f"| {form} | {accel_filter} | {delay} | {esc} | {cutoff:g} | {edge:g} |", flush=True
            )


if __name__ == "__main__":
    main()
