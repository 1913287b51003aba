"""Previews: particle pictures (preview.py, camera.py) and MP4s of them (video.py)."""
from .preview import render_image, render_particles
from .video import write_mp4

__all__ = ["render_image", "render_particles", "write_mp4"]
