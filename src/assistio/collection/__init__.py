"""The data collection task of the interface-aware paper (section III-D).

`schedule` draws the prompts, `task` is the state machine every driver of the task
shares, `screen` the terminal UI, `session` the real-time loop with a device and
`recorder` the columns of the collection file.
"""

from assistio.collection.recorder import Recorder
from assistio.collection.schedule import ACTIONS, TaskSettings, schedule
from assistio.collection.task import CollectionTask, Phase, PromptResult, Stage, TaskView, Tick

__all__ = [
    "ACTIONS",
    "CollectionTask",
    "Phase",
    "PromptResult",
    "Recorder",
    "Stage",
    "TaskSettings",
    "TaskView",
    "Tick",
    "schedule",
]
