"""Pictures: plots (matplotlib) and the dance video (software rasteriser + ffmpeg)."""
