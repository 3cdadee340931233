"""``pcv plot FILE``: the paper-style figures of a recording, as PNGs, no viewer needed.

::

    pcv plot run.mcap [--out DIR]

From the recorded ``state`` (estimated pose, pose error, slip ratios) and ``truth``
(true pose, contact slip) of the same frames it writes, with
:func:`allocator.plot.figures.write_figures`, ``path.png`` (the whole path, then the true
position's error along and across it and the estimate's error across it),
``slip.png`` (every wheel's slip ratios) and ``error.png`` (E(t), eq. 26, log scale), and
with :func:`allocator.plot.figures.write_wheel_slip` ``wheel_slip.png``: per wheel, a time
strip of its estimated slip and of its true contact slip, and the places on the true
path where it slipped, and with :func:`allocator.plot.figures.write_mu_estimate` ``mu.png``:
per wheel, the friction estimate against the true friction. The desired pose is the
estimated pose plus the pose error (both in W) of each state. The slip clip drawn is the
attached experiment's
(``[controller.estimator] slip_max``; the default without attachments). Frames without
both a state and a truth are left out (:func:`allocator.recording.reader.record_of_recording`);
a recording without truth (a real vehicle) has no true path and no E(t):
:class:`~allocator.errors.RecordingError`.

Imports ``allocator.plot.figures`` (matplotlib) when it plots; nothing of the plant.
"""

from __future__ import annotations

from pathlib import Path

from allocator.errors import PcvError
from allocator.recording.reader import Recording, read_recording, record_of_recording


def plot_recording(path: str | Path, out: str | Path | None = None) -> list[Path]:
    """Write the figures of the recording at ``path`` into ``out`` (default: a folder
    named after the file, beside it); return their paths: read the recording, build
    its run record (:func:`allocator.recording.reader.record_of_recording`), draw it
    (:mod:`allocator.plot.figures`).

    Raises:
        RecordingError: no frame has both a state and a truth.
    """
    from allocator.plot.figures import write_figures, write_mu_estimate, write_wheel_slip

    path = Path(path)
    out = Path(out) if out is not None else path.with_suffix("")
    recording = read_recording(path)
    record = record_of_recording(recording, require_truth=True)
    title = recording.info.get("experiment") or path.stem
    slip_max = _slip_max(recording)
    mu = write_mu_estimate(record, out, title)
    return [
        *write_figures([record], out, title, slip_max),
        write_wheel_slip(record, out, title, slip_max),
        *([] if mu is None else [mu]),
    ]


def _slip_max(recording: Recording) -> float:
    """The estimator's slip clip of the recorded run [-]: from the attached experiment,
    else the default (``EstimatorConfig.slip_max``)."""
    from allocator.estimation.estimator import EstimatorConfig
    from allocator.recording.replay import replay_config

    try:
        return replay_config(recording).settings.estimator.slip_max
    except PcvError:  # nothing attached, or files that no longer load: the default
        return EstimatorConfig.slip_max
