"""The analysis as text for a person: ``sphbench analyze`` without ``--json``, read from the
documented JSON (sphbench.outputs.results), so the two can never disagree. Each stage of the
analysis owns its lines (sphbench.analysis.stages); this is their order."""

from __future__ import annotations

from sphbench.analysis.stages.chronometry import ChronometryStage
from sphbench.analysis.stages.indexing import IndexingStage
from sphbench.analysis.stages.notes import NotesStage
from sphbench.analysis.stages.points import PointsStage
from sphbench.analysis.stages.segments import SegmentsStage
from sphbench.analysis.stages.thermal import ThermalStage
from sphbench.analysis.stages.timebase import TimebaseStage
from sphbench.analysis.stages.uncertainty import UncertaintyStage

SECTIONS = (NotesStage.header_lines, IndexingStage.summary_lines, ChronometryStage.summary_lines,
            SegmentsStage.summary_lines, TimebaseStage.summary_lines, IndexingStage.outlier_lines,
            UncertaintyStage.summary_lines, ChronometryStage.periods_lines,
            ThermalStage.summary_lines, PointsStage.isochronism_lines,
            PointsStage.positions_lines, UncertaintyStage.stability_lines,
            NotesStage.summary_lines)


def timebase_lines(j: dict) -> list[str]:
    """What the seconds of every figure are: the PPS's (SI) or the DS3231's."""
    return TimebaseStage.summary_lines(j)


def format_summary(j: dict) -> str:
    """The summary of an analysis' JSON ``j``: every stage's lines, in order."""
    return "\n".join(line for section in SECTIONS for line in section(j))
