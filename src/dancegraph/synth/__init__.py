"""Motion synthesis: beat-matched graph search, time warping, foot locking.

* :mod:`~dancegraph.synth.search`: :func:`choreograph` and :func:`search_path` (the entry points).
* :mod:`~dancegraph.synth.params`: :class:`SearchParams`, every knob, validated.
* :mod:`~dancegraph.synth.plan`: the beat sets and their intensities.
* :mod:`~dancegraph.synth.tables`: a graph's tables for the inner loops, cached per graph.
* :mod:`~dancegraph.synth.beam`: filling one beat set from every beam path.
* :mod:`~dancegraph.synth.warp`: a searched path played on its beats (:func:`realise`).
* :mod:`~dancegraph.synth.footlock`: foot contacts and locking.
* :mod:`~dancegraph.synth.report`: ``report.json``, its metrics, the random-walk baseline.
"""
