"""simradar: LiDAR to automotive-radar simulation in the nuScenes radar format."""

__version__ = "0.1.0"
