"""Writing a :class:`~fieldkit.io.recording.Recording` as a real ROS recording (DESIGN §8 layout)."""

from fieldkit.io.writers.bags import FORMATS, write_recording
from fieldkit.io.writers.noise import OdomNoise, add_odometry_noise

__all__ = ["write_recording", "FORMATS", "OdomNoise", "add_odometry_noise"]
