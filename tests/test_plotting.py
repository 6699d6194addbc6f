"""Figure labels that carry meaning (cheap: no flights; made-up metrics and faults)."""

import types

import numpy as np

from hexajax import plotting


def _metrics(rotors_mask, fdi_time=5.2, crashed=False, reason=0):
    return types.SimpleNamespace(
        fdi_rotors=rotors_mask,
        fdi_time_s=fdi_time,
        crashed=crashed,
        crash_time_s=6.0,
        crash_reason=reason,
    )


def _faults():
    return types.SimpleNamespace(
        onset=np.array([5.0, 12.0]),
        motor=np.array([1, 4]),
        alpha=np.array([0.0, 0.4]),
        offset=np.zeros(2),
        reversed=np.zeros(2),
    )


def test_fdi_marker_claims_only_the_first_isolation_time():
    """Two rotors isolated by the end: the marker at the first isolation names neither as the
    one isolated then; the title lists both as isolated by the end."""
    two = _metrics(0b10010)
    assert plotting.fdi_label(two) == "FDI: first isolation (one of r2, r5)"
    assert plotting.fdi_label(_metrics(0b10)) == "FDI: first isolation (r2)"
    title = plotting.flight_title("tdc+fdi", "typical", 3.0003, two)
    assert title == "tdc+fdi, typical sensors, T/W 3.00\nFDI: isolated by the end: r2, r5"
    events = plotting.flight_events(_faults(), 20.0, two)
    assert [e[1] for e in events] == [
        "F1 r2",
        "FDI: first isolation (one of r2, r5)",
        "F2 α=0.4 r5",
    ]


def test_crash_marker_names_the_reason_and_shades():
    events = plotting.flight_events(_faults(), 20.0, _metrics(0, np.inf, True, 2))
    assert (6.0, "crash: tilt (state frozen after)", "black") in events
    assert plotting._is_crash(plotting.crash_label()) and not plotting._is_crash("F1 r2")


def test_rotor_legend_names_the_faults():
    assert plotting.rotor_labels(6, _faults(), 20.0) == [
        "r1",
        "r2 (F1 @5 s)",
        "r3",
        "r4",
        "r5 (F2 α=0.4 @12 s)",
        "r6",
    ]
    assert plotting.rotor_labels(2) == ["r1", "r2"]
