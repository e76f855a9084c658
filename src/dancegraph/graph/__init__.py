"""Motion analysis: key-pose segments, the node distance, the motion graph.

A map, bottom up (each module imports only those above it)::

    params      BuildParams: the validated build parameters, MAX_FPS
    segment     key-pose nodes, segment energy, big/tiny
    distance    eq. 3 in closed form: windows, blocks of the all-pairs distance, alignment
    blend       what a transition plays, its rejection test, refinement
    elements    Segment, Edges, Blends, the CSR adjacency
    fileformat  the graph file (npz + JSON metadata)
    model       MotionGraph
    candidates  candidate transitions over blocks of clips
    stages      the build's stages: segment, windows, blend and reject, prune, assemble
    store       the one graph cache, load_graph
    build       build_graph (the public entry), graph_windows
    walk        random walks, placement, assembly of a path
"""
