"""Writing the calibration: a payload YAML (mergeable into a mission) and a JSON report."""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

import numpy as np
import yaml

from formation_opt.core import atomic_write_set, json_clean
from formation_opt.model import CALIBRATE_DRONE_KEYS, system_from_dict

from ._calibrate import FRAME_TEXT, CalibrationResult


def _r(x, nd: int = 6):
    """Round floats (recursively) for a readable file."""
    x = json_clean(x)
    if isinstance(x, float):
        return float(round(x, nd)) if abs(x) >= 1e-3 or x == 0 else float(f"{x:.4g}")
    if isinstance(x, list):
        return [_r(v, nd) for v in x]
    if isinstance(x, dict):
        return {k: _r(v, nd) for k, v in x.items()}
    return x


def payload_section(result: CalibrationResult, *, frame: str = "attachment",
                    mass_from_log: bool = False, log_name: str = "", report_name: str | None = None
                    ) -> dict:
    """The ``payload`` mapping to write (the README's mission-file contract; diagnostics under ``estimate``).

    Parameters
    ----------
    result : CalibrationResult
    frame : {"attachment", "up", "user"}
        Write ``attachments`` in the eq. 8.7 attachment frame; in that frame turned 180 deg about
        its x axis when its z axis points down in the hovers (``up``); or rotated into the system
        file's payload frame (``user``, needs attachments in the system file).
    mass_from_log : bool
        Write the estimated mass as ``mass`` (default: the configured one when there is one).
    """
    est = result.estimate
    user = result.user_frame
    if frame == "user" and user is None:
        raise ValueError("frame 'user' needs payload.attachments in the system file")
    flip = np.diag([1.0, -1.0, -1.0]) if (frame == "up" and result.z_down) else np.eye(3)
    att = est.attachments_m @ flip if frame != "user" else user["attachments_user_frame_m"]
    use_est_mass = mass_from_log or result.configured_mass_kg is None
    mass = est.mass_kg if use_est_mass else result.configured_mass_kg
    if frame == "user":
        frame_text = ("the system file's payload frame (the attachment-frame estimate rotated by "
                      "estimate.rotation_from_attachment_frame)")
    elif frame == "up" and result.z_down:
        frame_text = (FRAME_TEXT + "; then turned 180 deg about its x axis (y and z negated) so "
                      "that z points up in the hovers")
    else:
        frame_text = FRAME_TEXT
    e = {
        "success": result.success,
        "status": result.status.value,
        "message": result.message,
        "method": "thesis eqs. 8.4-8.11 (signs of docs/model.md), weighted least squares"
                  + ("" if est.robust == "none" else f", robust IRLS ({est.robust})"),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "log": log_name,
        "complete": result.success,  # deprecated (kept for one version): use "success"
        "mass_source": "estimate" if use_est_mass else "configured",
        "mass_estimate_kg": est.mass_kg,
        "mass_std_kg": est.mass_std_kg,
        "configured_mass_kg": result.configured_mass_kg,
        "attachment_frame": FRAME_TEXT,
        "attachments_attachment_frame_m": est.attachments_m,
        "ci95_attachment_frame_m": est.ci95_m,
        "com_from_attachment_centroid_m": est.com_from_centroid_m,
        "samples_used": est.n_samples,
        "hover_windows": est.n_windows,
        "residual_rms": est.residual_rms,
        "singular_values": est.singular_values,
        "condition_number": est.condition_number,
        "tilt_spread_deg": est.tilt_spread_deg,
        "observable": bool(est.observable),
        "unobservable_direction": est.unobservable_direction,
    }
    if user is not None:
        e["rotation_from_attachment_frame"] = user["rotation"]
        e["rpy_deg_from_attachment_frame"] = user["rpy_deg"]
        e["attachments_user_frame_m"] = user["attachments_user_frame_m"]
        e["shape_rms_vs_system_file_m"] = user["shape_rms_m"]
        e["com_shift_vs_system_file_m"] = user["com_shift_m"]
    if result.warnings:
        e["warnings"] = list(result.warnings)
    if report_name:
        e["report"] = report_name
    return {"mass": mass, "frame": frame_text, "attachments": att, "estimate": e}


def payload_yaml(result: CalibrationResult, *, keep: dict | None = None, **kw) -> str:
    """The payload YAML text (header comments + ``payload:``); ``keep`` holds extra payload keys
    carried over from the system file (``name``, ``description``)."""
    sec = _r(payload_section(result, **kw))
    if keep:
        sec = {**keep, **sec}
    names = result.names
    head = [
        "# Payload calibration written by `formation-opt calibrate` (thesis eqs. 8.4-8.11).",
        f"# attachments: r_i, payload COM -> cable attachment of drone i ({', '.join(names)}), metres,",
        f"# in {sec['frame']}.",
        "# Use: replace the `payload:` section of a system / mission file with this one. A waypoint's",
        "# rpy_deg then rotates THIS frame (R = Rz(yaw) Ry(pitch) Rx(roll), payload frame -> world),",
        "# so plan payload orientations relative to it. Diagnostics under payload.estimate are ignored",
        "# by the solver.",
    ]
    if not sec["estimate"]["success"]:
        head.append("# INCOMPLETE: the COM along payload.estimate.unobservable_direction is NOT observed;")
        head.append("# see payload.estimate.warnings for the hovers to fly.")
    body = yaml.safe_dump({"payload": sec}, sort_keys=False, default_flow_style=None, width=100,
                          allow_unicode=True)
    return "\n".join(head) + "\n" + body


def check_round_trip(text: str, system_raw: dict, source: str) -> None:
    """The written payload must load as a system's payload (raises if not)."""
    data = yaml.safe_load(text)
    merged = dict(system_raw)
    merged["payload"] = data["payload"]
    # only the payload is under test: the drones need what calibrate needed, no thrust limits
    sysm = system_from_dict(merged, source, require_payload=True,
                            require_drone=CALIBRATE_DRONE_KEYS)
    if not np.allclose(sysm.payload.attachments_m, np.asarray(data["payload"]["attachments"])):
        raise RuntimeError("round trip of the payload YAML failed")  # pragma: no cover


def report_dict(result: CalibrationResult) -> dict:
    """Everything, JSON-ready."""
    log = result.log
    out = {
        "success": result.success,
        "status": result.status.value,
        "message": result.message,
        # deprecated (kept for one version): use "success" / "status"
        "outcome": "complete" if result.success else "incomplete",
        "drones": list(result.names),
        "frame": FRAME_TEXT,
        "log": {"source": log.source, "format": log.fmt, "rows": log.rows_total,
                "rows_dropped_nonfinite": log.rows_dropped, "frames": log.n_frames,
                "aligned_to_common_grid": log.aligned},
        "selection": result.selection.as_dict(),
        "n_slack_frames_dropped": result.n_slack_dropped,
        "slack_frames_dropped": result.n_slack_dropped,  # deprecated: "n_slack_frames_dropped"
        "configured_mass_kg": result.configured_mass_kg,
        "estimate": None if result.estimate is None else result.estimate.as_dict(),
        "user_frame": result.user_frame,
        "warnings": list(result.warnings),
    }
    return json_clean(out)


def write_outputs(result: CalibrationResult, output: str | Path, report: str | Path | None,
                  system_raw: dict, system_source: str, **kw) -> tuple[Path, Path | None]:
    """Validate, then write the payload YAML and (optionally) the JSON report as one set
    (:func:`formation_opt.core.atomic_write_set`: a failure leaves neither file changed)."""
    raw_pay = system_raw.get("payload") if isinstance(system_raw, dict) else None
    keep = {k: raw_pay[k] for k in ("name", "description")
            if isinstance(raw_pay, dict) and k in raw_pay}
    text = payload_yaml(result, report_name=None if report is None else str(report), keep=keep,
                        **kw)
    check_round_trip(text, system_raw, system_source)
    files = [(output, text, "-o")]
    if report is not None:
        files.append((report, json.dumps(report_dict(result), indent=2) + "\n", "--report"))
    paths = atomic_write_set(files)
    return paths[0], (paths[1] if report is not None else None)
