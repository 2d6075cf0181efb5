"""Rerun recordings of the coordinated motion, written off-screen, and their headless review.

Light on import: rerun, fcl and trimesh are imported inside the functions that use them.
"""

from .record import MODES as MODES
from .record import record_run as record_run
from .review import format_review as format_review
from .review import load_recording as load_recording
from .review import read_joint_values as read_joint_values
from .review import render_screenshot as render_screenshot
from .review import review_recording as review_recording
from .timewarp import sequential_states as sequential_states
from .timewarp import unscheduled_states as unscheduled_states
from .timewarp import validate_path as validate_path
from .timewarp import waits_per_robot as waits_per_robot
