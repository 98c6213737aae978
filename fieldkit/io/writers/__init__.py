"""Writing a :class:`~fieldkit.recording.recording.Recording` as a real ROS recording (DESIGN §8 layout)."""

from fieldkit.io.writers.bags import FORMATS, output_path, write_recording
from fieldkit.io.writers.noise import OdomNoise, add_odometry_noise

__all__ = ["write_recording", "output_path", "FORMATS", "OdomNoise", "add_odometry_noise"]
