"""Music analysis: audio files, beat tracking, tempo editing (WSOLA).

* :mod:`~dancegraph.audio.io` — read and write audio files, resample.
* :mod:`~dancegraph.audio.beats` — :class:`~dancegraph.audio.beats.Beats`,
  :func:`~dancegraph.audio.beats.detect_beats` (the entry point), beat files.
* :mod:`~dancegraph.audio.onset` — onset features (spectrogram, flux, envelope).
* :mod:`~dancegraph.audio.tracker` — the default tracker and its parameters.
* :mod:`~dancegraph.audio.tempo` — tempo salience and the beat HMM's Viterbi decoding.
* :mod:`~dancegraph.audio.downbeats` — meter and downbeats.
* :mod:`~dancegraph.audio.paper` — the paper's low-pass volume-peak tracker.
* :mod:`~dancegraph.audio.sources` — a dance's beats: file, ``--bpm`` grid or detection.
* :mod:`~dancegraph.audio.demo` — the demo song, synthesised in code.
* :mod:`~dancegraph.audio.tsm`, :mod:`~dancegraph.audio.timemap` — WSOLA tempo edits
  and the time map they induce.
"""
