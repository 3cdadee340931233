"""``pcv plot FILE``: the paper-style figures of a recording, as PNGs, no viewer needed.

::

    pcv plot run.mcap [--out DIR]

From the recorded ``state`` (estimated pose, pose error, slip ratios) and ``truth``
(true pose, contact slip) of the same frames it writes, with
:func:`allocator.plot.figures.write_figures`, ``path.png`` (desired vs true vs estimated path),
``slip.png`` (wheel 1's slip ratios) and ``error.png`` (E(t), eq. 26), and with
:func:`allocator.plot.figures.write_wheel_slip` ``wheel_slip.png``: the true path coloured by
each wheel's estimated slip, which shows where a wheel slipped. The desired pose is
the estimated pose plus the pose error (both in W) of each state. Frames without
both a state and a truth are left out; a recording without truth (a real vehicle)
has no true path and no E(t): :class:`~allocator.recording.mcap_file.RecordingError`.

Imports ``allocator.plot.figures`` (matplotlib) when it plots; nothing of the plant.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allocator.recording.reader import Recording, read_recording
from allocator.recording.writer import RecordingError
from allocator.recording.replay import recorded_mode


@dataclass
class RecordedRun:
    """The recorded time series of the figures, one row per frame with a state and a
    truth (the fields :func:`allocator.plot.figures.write_figures` reads of a ``RunRecord``).

    Attributes:
        mode: the recorded mode; time: (N,) frame stamps [s]; desired, actual,
        estimated: (N, 3) poses (x, y, psi) in W [m, m, rad]; error: (N,) E(t) [m];
        slip: (N, 8) estimated slip ratios [-]; contact_slip: (N, 4) true contact
        slip speed per wheel [m/s].
    """

    mode: str
    time: np.ndarray
    desired: np.ndarray
    actual: np.ndarray
    estimated: np.ndarray
    error: np.ndarray
    slip: np.ndarray
    contact_slip: np.ndarray


def run_of_recording(recording: Recording) -> RecordedRun:
    """The :class:`RecordedRun` of a recording.

    Raises:
        RecordingError: no frame has both a state and a truth.
    """
    states = recording.by_seq("state")
    truths = recording.by_seq("truth", "seq")
    seqs = sorted(states.keys() & truths.keys())
    if not seqs:
        raise RecordingError(f"{recording.path}: no frame with both a state ({len(states)}) and "
                             f"a truth ({len(truths)}); the figures need both")
    rows = [(states[k], truths[k]) for k in seqs]
    estimated = np.array([s.pose for s, _ in rows])
    desired = estimated + np.array([s.pose_error for s, _ in rows])
    actual = np.array([t.pose for _, t in rows])
    return RecordedRun(
        recorded_mode(recording) or rows[0][0].mode, np.array([s.frame_stamp for s, _ in rows]),
        desired, actual, estimated, np.hypot(*(desired[:, :2] - actual[:, :2]).T),
        np.array([s.slip for s, _ in rows]),
        np.array([np.hypot(t.contact_slip[:, 0], t.contact_slip[:, 1]) for _, t in rows]))


def plot_recording(path: str | Path, out: str | Path | None = None) -> list[Path]:
    """Write the figures of the recording at ``path`` into ``out`` (default: a folder
    named after the file, beside it); return their paths."""
    from allocator.plot.figures import write_figures, write_wheel_slip

    path = Path(path)
    out = Path(out) if out is not None else path.with_suffix("")
    recording = read_recording(path)
    run = run_of_recording(recording)
    title = recording.info.get("experiment") or path.stem
    return [*write_figures([run], out, title), write_wheel_slip(run, out, title)]
