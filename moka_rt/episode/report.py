"""A self-contained ``report.html`` of an episode: the plan, each subtask's marks, reply,
affordance picture, outcome and timings, and the video's key frames."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from moka_rt.episode.record import EpisodeRecord, write_atomic

_STYLE = """
body{font:14px/1.45 system-ui,sans-serif;margin:24px;max-width:1400px;color:#222}
h1{font-size:22px;margin:0 0 4px} h2{font-size:18px;margin:28px 0 8px}
.ok{color:#1a7f37;font-weight:600} .bad{color:#c0392b;font-weight:600}
table{border-collapse:collapse;margin:8px 0} td,th{border:1px solid #ddd;padding:4px 8px;
text-align:left;vertical-align:top} th{background:#f5f5f5}
.pics{display:flex;gap:12px;flex-wrap:wrap} .pics img{max-width:640px;width:100%;
border:1px solid #ccc} pre{background:#f7f7f7;padding:8px;white-space:pre-wrap;
max-height:320px;overflow:auto;font-size:12px} .meta{color:#666}
"""


def _img(folder: Path, name: str, alt: str) -> str:
    path = folder / name
    if not name or not path.exists():
        return ""
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _outcome(outcome: str) -> str:
    cls = "ok" if outcome == "success" else "bad"
    return f'<span class="{cls}">{html.escape(outcome or "-")}</span>'


def render_report(folder: Path, record: EpisodeRecord) -> str:
    e = html.escape
    parts = [
        f"<!doctype html><meta charset='utf-8'><title>MOKA episode {e(record.task)} "
        f"seed {record.seed}</title><style>{_STYLE}</style>",
        f"<h1>{e(record.task)} &middot; seed {record.seed} &middot; "
        f"{_outcome('success' if record.success else record.outcome)}</h1>",
        f"<p><b>Instruction:</b> {e(record.instruction)}</p>",
        f"<p class='meta'>VLM: {e(record.vlm_backend)} ({e(record.vlm_model)})"
        + (
            " &mdash; the oracle answers from the simulator's ground truth: this measures "
            "the runtime and the execution, not a model"
            if record.vlm_backend == "oracle"
            else ""
        )
        + f" &middot; clock {e(record.clock)} &middot; {record.duration_s:.1f} s</p>",
    ]
    parts.append(
        "<h2>Plan</h2><table><tr><th>#</th><th>instruction</th><th>grasped</th>"
        "<th>unattached</th><th>motion</th><th>outcome</th></tr>"
    )
    for i, s in enumerate(record.plan):
        outcome = record.subtasks[i].outcome if i < len(record.subtasks) else "not run"
        parts.append(
            f"<tr><td>{i + 1}</td><td>{e(s.instruction)}</td>"
            f"<td>{e(s.object_grasped)}</td><td>{e(s.object_unattached)}</td>"
            f"<td>{e(s.motion_direction)}</td><td>{_outcome(outcome)}</td></tr>"
        )
    parts.append("</table>")
    if record.plan_error:
        parts.append(f"<p class='bad'>Plan failed: {e(record.plan_error)}</p>")
    parts.append(f"<div class='pics'>{_img(folder, record.plan_image, 'plan input')}</div>")
    for sub in record.subtasks:
        parts.append(
            f"<h2>Subtask {sub.index + 1}: {e(sub.instruction)} "
            f"&middot; {_outcome(sub.outcome)}</h2>"
        )
        for att in sub.attempts:
            timings = ", ".join(f"{k} {v:.2f}" for k, v in sorted(att.timings.items()))
            parts.append(
                f"<h3>Attempt {att.attempt}: {_outcome(att.outcome)} "
                f"<span class='meta'>{e(att.reason)}</span></h3>"
            )
            parts.append(
                "<div class='pics'>"
                + _img(folder, att.marks_image, "marks")
                + _img(folder, att.affordance_image, "affordance")
                + "</div>"
            )
            rows = {
                "reply": json.dumps(
                    att.reply and {k: getattr(att.reply, k) for k in att.reply.__struct_fields__}
                ),
                "judged against ground truth": "; ".join(att.judged_problems) or "matches",
                "lifted points": json.dumps(
                    {k: [round(v, 3) for v in p] for k, p in att.points.items()}
                ),
                "grasp": json.dumps(
                    att.grasp
                    and {
                        "position": [round(v, 3) for v in att.grasp.position],
                        "yaw": round(att.grasp.yaw, 3),
                        "width": round(att.grasp.width, 3),
                    }
                ),
                "motion": f"{att.motion_status} {att.motion_reason}".strip(),
                "check": str(att.checked),
                "timings (s)": timings,
            }
            parts.append(
                "<table>"
                + "".join(f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in rows.items())
                + "</table>"
            )
            if att.reply_text:
                parts.append(
                    f"<details><summary>VLM reply</summary><pre>{e(att.reply_text)}</pre></details>"
                )
    if record.video:
        parts.append(
            f"<h2>Video</h2><p><a href='{e(record.video)}'>{e(record.video)}</a> (top camera)</p>"
        )
        parts.append(f"<div class='pics'>{_img(folder, 'video_strip.png', 'key frames')}</div>")
    return "\n".join(parts)


def write_report(folder: Path, record: EpisodeRecord) -> Path:
    path = folder / "report.html"
    write_atomic(path, render_report(folder, record).encode())
    return path
