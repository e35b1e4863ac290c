"""Label vocabulary shared by the simulator, the models and the robot link.

Pure Python, with no dependency of its own (the robot bridge keeps its own copy of the gesture
names, checked equal to these by a test).
"""

#: The five interaction gestures of the paper's protocol (Section V-A), in label order.
GESTURES: tuple[str, ...] = ("wave", "beckon", "push", "swipe_left", "swipe_right")

#: Non-gesture motion used for the reject class (the pipeline must answer NONE).
REJECT_MOTIONS: tuple[str, ...] = ("walk", "sit_down", "scratch_head", "idle", "pass_behind")

#: The label of a rejected or unusable input; never sent to the robot as a command.
NONE = "none"
