"""Why the tracker predicts what it predicts: :class:`TrackerDiagnostics` and its text."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from coreach.predict.ballistic import BallisticConfig, BallisticFit
from coreach.predict.model_choice import FlightDetector

__all__ = ["TrackerDiagnostics", "fit_reason", "model_reason", "diagnose"]


@dataclass(frozen=True)
class TrackerDiagnostics:
    """Why the tracker predicts what it predicts (a snapshot).

    Attributes:
        model: The model in use (``"ballistic"`` or ``"carried"``).
        model_reason: Why: the configuration, or the test that switched to it, with its figures.
        flight_start: Start of the free flight in use [s] (None when carried).
        fit_reason: What the current prediction is fitted to: samples, window, drag, outliers.
        events: The latest model switches, release refinements, clock steps and track resets
            (oldest first, at most 32), each with its time and reason.
        downweighted: Samples of the current fit down-weighted below one half as outliers
            (offset runs, bad samples; rejected samples are in :attr:`ObjectTracker.counters`).
    """

    model: str
    model_reason: str
    flight_start: float | None
    fit_reason: str
    events: tuple[str, ...]
    downweighted: int = 0


def model_reason(configured: str, model: str, detector: FlightDetector, min_samples: int) -> str:
    """Why ``model`` is in use: the configuration, or the detector's last test."""
    if configured == "carried":
        return "configured: always carried"
    if detector.model == "ballistic" and model == "carried":
        return f"{detector.reason} (fewer than {min_samples} flight samples yet: carried)"
    return detector.reason


def fit_reason(fit: BallisticFit, config: BallisticConfig, start: float, detector: FlightDetector) -> str:
    """What the flight fit ``fit`` is fitted to: its samples from ``start`` [s], window, drag,
    let-go (B5), outliers and residual."""
    drag = {
        "none": "no drag",
        "known": f"drag k = {fit.drag_coefficient:.4f} /m (known)",
        "estimate": f"drag k = {fit.drag_coefficient:.4f} /m (estimated, prior {config.drag_coefficient} +- {config.drag_prior_std})",
    }[config.drag]
    if detector.flight_start is None:
        why = f"the {config.window_s} s window"
    else:
        release = f"release t={detector.flight_start:.4f}"
        if detector.release_found:
            release += f" +- {detector.flight_start_std * 1e3:.1f} ms"
        why = f"the later of the {release} and the {config.window_s} s window"
    letgo = f", {fit.n_letgo} of them before the release fitted as the let-go (B5, a fading push)" if fit.n_letgo else ""
    return (
        f"ballistic fit of {fit.n_samples} samples from t={start:.4f} ({why}{letgo}) to t={fit.t_ref:.4f}, "
        f"gravity known, {drag}, "
        f"{fit.n_downweighted} down-weighted as outliers, residual {fit.rms_residual * 1e3:.1f} mm RMS"
    )


def diagnose(
    model: str, reason: str, flight_start: float | None, fit: BallisticFit | None, fit_text: str, events: Iterable[str],
) -> TrackerDiagnostics:
    """The snapshot of ``model`` (its ``reason``), the flight start (kept only when ballistic),
    the flight ``fit`` if any and ``fit_text`` describing what the prediction is fitted to."""
    return TrackerDiagnostics(
        model, reason, flight_start if model == "ballistic" else None, fit_text, tuple(events),
        fit.n_downweighted if fit is not None else 0,
    )
