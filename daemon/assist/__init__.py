"""The assist laws: TTC (Fig. 5), the proposed method (Fig. 6) and the conventional baseline."""

from .conventional import ConventionalAssist, ConventionalParams, NoAssist
from .output import AssistLaw, AssistOutput
from .proposed import ProposedAssist, ProposedParams
from . import ttc
from .ttc import arcs_time_to_collision, time_to_collision

__all__ = [
    "AssistLaw",
    "AssistOutput",
    "ConventionalAssist",
    "ConventionalParams",
    "NoAssist",
    "ProposedAssist",
    "ProposedParams",
    "arcs_time_to_collision",
    "time_to_collision",
]
