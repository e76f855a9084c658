"""Music analysis: audio files, beat tracking, tempo editing (WSOLA)."""
