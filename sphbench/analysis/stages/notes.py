"""Stage 8: the run's own facts (its file, its status, whether it is still being recorded,
its event log) and every note the stages made, in the order they made them."""

from __future__ import annotations

from dataclasses import dataclass

from sphbench.runfile import RunData

RATE_DEFINITION = "rho = 86400 (T - T0) / T, s/day, positive when T is longer"


@dataclass
class NotesStage:
    notes: list[str]

    def json(self, run: RunData) -> dict:
        counts: dict[str, int] = {}
        for _, _, kind, _ in run.events:
            counts[kind] = counts.get(kind, 0) + 1
        return {"file": str(run.path), "rate_definition": RATE_DEFINITION,
                "in_progress": bool(run.in_progress), "status": run.attrs.get("status"),
                "events_log": counts, "notes": self.notes}

    @staticmethod
    def header_lines(j: dict) -> list[str]:
        status = j.get("status") or "unknown"
        if j.get("in_progress"):
            status += " (still being recorded: as of the last flush)"
        return [f"run            {j['file']}", f"status         {status}"]

    @staticmethod
    def summary_lines(j: dict) -> list[str]:
        lines = []
        if j["events_log"]:
            lines.append("event log      " + ", ".join(f"{k} {v}" for k, v in
                                                       sorted(j["events_log"].items())))
        lines += [f"note           {n}" for n in j["notes"]]
        lines.append("rates: rho = 86400 (T - T0)/T, positive when the period is longer (slow)")
        return lines


def run_notes(run: RunData) -> list[str]:
    """What the file's state says before any fit: still being written, or not closed."""
    notes = []
    if run.in_progress:
        notes.append("the run is still being recorded: this analysis is as of its last flush "
                     "(within a second of now)")
    elif run.attrs.get("status") == "running":
        notes.append("the run did not close cleanly (killed, or its machine stopped); "
                     "analysing everything flushed")
    return notes
