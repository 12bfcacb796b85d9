"""Tolerances and defaults in one place, grouped by the stage that reads them.

Distances named ``*_CUBES`` are in units of the cube edge ``l = 2 / r`` of the grid; ``*_REL``
are fractions of a model's size. Where a value was chosen by measurement, the comment names
the benchmark; the figures are in docs/benchmarks.md.
"""

# ---------------------------------------------------------------- frame and grid

#: The model's bounding box is mapped into [-FRAME_HALF_EXTENT, FRAME_HALF_EXTENT]^3.
FRAME_HALF_EXTENT = 0.9
#: Grid resolutions the package is tuned for (any r >= MIN_RESOLUTION works).
RESOLUTIONS = (32, 64, 128)
MIN_RESOLUTION = 8

# ---------------------------------------------------------------- ground truth and datasets

#: An edge is sharp when the normals of its two faces differ by more than this (degrees).
SHARP_ANGLE_DEGREES = 10.0
#: GT polyline sampling step, as a fraction of the cube edge of the finest grid built.
GT_SAMPLING_STEP_CUBES = 0.1
#: Default number of points sampled on a CAD model's surface.
DEFAULT_POINTS = 16384
#: The most points each resolution's model reads (extract subsamples a larger cloud to this
#: many unless --points says otherwise; another resolution reads DEFAULT_POINTS). The 64^3
#: model, trained on 8192-16384 points, reads the real val parts' clouds of 32768 points
#: better than of 16384 (fitted HD 0.103 -> 0.098, curve precision 0.913 -> 0.923, R_o / P_o
#: 0.863 / 0.894 -> 0.873 / 0.910; 40 synthetic parts: HD 0.155 -> 0.134) and of 65536
#: worse (HD 0.111); the 32^3 model gains nothing from 32768 (sigma l/4: HD 0.196 -> 0.195,
#: curve precision 0.720 -> 0.672).
#: docs/benchmarks.md, "Denser clouds".
MODEL_POINTS = {32: DEFAULT_POINTS, 64: 32768}
#: build-dataset: default grid resolutions of an item (the paper trains at 32^3 and 64^3).
DATASET_RESOLUTIONS = (32, 64)
#: Seconds a worker process may take by default on one model or file (build-dataset,
#: roundtrip, inspect: OpenCascade can hang on a bad one); --timeout sets it.
WORKER_TIMEOUT_S = 600.0
#: A partial cloud (a scan, a training view) is asked for, and scored against, the GT
#: within this many cubes (Chebyshev) of a cube holding one of its points.
VISIBLE_REACH_CUBES = 1

# ---------------------------------------------------------------- refinement (seed 000, A.2)

#: Reconnection distance delta_r, in frame units: the paper's 4 l, which it chose at
#: r = 64, so 4 cubes at 64^3 and 2 at 32^3. On predicted 32^3 grids 4 cubes joined ends of
#: different curves: 2 measured fitted HD -0.004 and curve precision +0.010 on the real val
#: parts, precision +0.013 to +0.026 on the noisy, sparse and scanned clouds, recall -0.001
#: to -0.011; at 64^3, 3 or 6 cubes measured no better than 4 (docs/benchmarks.md,
#: "Reconnection distance as the paper's, in frame units"). ``RefineOptions``'
#: ``reconnect_distance_cubes`` overrides it in cube edges.
RECONNECT_DISTANCE = 0.125
#: Tangent consistency t1.t2 + t2.t3 must exceed this to reconnect.
RECONNECT_CONSISTENCY = 2.0**0.5
#: Paths from a degree-1 vertex with fewer vertices than this are removed (N_p; the paper's
#: 5 dropped real short curves and the ends of partly found ones: 3 measured better on the
#: real val split, the synthetic test split and the oracle, docs/benchmarks.md "Refinement
#: defaults on predicted grids").
MIN_PATH_VERTICES = 3
#: Two paths between the same end points closer than this are one (delta_p; the paper's
#: 2 l, mean Chamfer distance; nerve_cad.graph.refine's default the Hausdorff distance, and
#: 1 l: at 2 l the two sides of a chamfer or a step, about a cube apart, became one) ...
MULTIPATH_DISTANCE_CUBES = 1.0
#: ... and (beyond the paper) their mean distance is under this: one curve traced twice
#: through neighbouring cubes, not two real curves 1-3 l apart (steps, counterbores).
MULTIPATH_MEAN_CUBES = 0.75
#: On a ground-truth grid (``exact=True``) paths merge only within this Hausdorff distance:
#: there a curve is not traced twice, and paths 0.6-2 l apart are real close curves.
MULTIPATH_EXACT_DISTANCE_CUBES = 0.6
#: B-rep constraint (beyond the paper): dangling branches at least this long stay (a sharp
#: edge running into a fillet, a curve the network found in part); ``float("inf")`` is the
#: paper's 2-core rule. 8 l trimmed the found part of half-found curves (2 l measured better,
#: same section as MIN_PATH_VERTICES).
PROTRUDING_KEEP_CUBES = 2.0
#: Corner reconnection (beyond the paper): two ends' tangent rays must pass this close.
CORNER_RECONNECT_MISS_CUBES = 1.0
#: An isolated pair of joined cubes on a ground-truth grid is a hole under a cube across,
#: cut once by a cube face (kept, fitted as the circle with the two points as a diameter),
#: when no other cube point is this close to either point (else it is a piece of them).
TINY_LOOP_CLEARANCE_CUBES = 1.0

# ---------------------------------------------------------------- fitting (nerve_cad/fit/)

#: Closed paths are circles when the circle fit's mean squared error is under this (the
#: paper's value, squared frame units) ...
CIRCLE_FIT_TOLERANCE = 1e-3
#: ... and no vertex is farther than this from the fitted circle.
CIRCLE_MAX_DEVIATION_CUBES = 0.4
#: An open path is a Line when no vertex is farther than this from its chord.
LINE_FIT_TOLERANCE_CUBES = 0.5
#: An open path is a circular arc when no vertex is farther than this from the arc.
ARC_FIT_TOLERANCE_CUBES = 0.35
#: The circle and arc tolerances above suit exact points; ``fit_curves`` scales them by the
#: PWL's point scatter (``fit.pwl_noise``) over this, up to the NOISY caps.
FIT_NOISE_REFERENCE_CUBES = 0.14
CIRCLE_MAX_DEVIATION_NOISY_CUBES = 1.0
ARC_FIT_TOLERANCE_NOISY_CUBES = 0.5
#: Junctions move to the least-squares meeting point of the incident end tangent lines,
#: each fitted to this many path vertices next to the junction ...
JUNCTION_TANGENT_VERTICES = 4
#: ... unless that point is farther than this from the junction's cube point ...
JUNCTION_MAX_SHIFT_CUBES = 1.5
#: ... on a network's grid (not exact) this frame distance: 1.5 cubes of 64^3, 0.75 of
#: 32^3. Its tangent lines are fitted to predicted points, and at 32^3 moving a junction
#: 1.5 cubes put it off the GT more often than on it (real val: 0.75 cubes fitted HD
#: -0.0012, precision +0.0024); at 64^3 fewer cubes lost curve recall (0.75: -0.0004 to
#: -0.0008, the example scan's 0.993 -> 0.978) (docs/benchmarks.md, "Splines and
#: junctions held to their polyline").
JUNCTION_MAX_SHIFT_PREDICTED = 1.5 * 2.0 / 64
#: ... or the cube point is farther than this from every incident tangent line: a rounded
#: corner (a fillet under a few cubes) whose cube point lies on the fillet.
JUNCTION_ON_LINE_CUBES = 0.2
#: On a ground-truth grid, an open path of at least ELLIPSE_MIN_VERTICES vertices that is no
#: line or arc is fitted whole, not split at its sharp turns, when one elliptic arc (minor
#: radius at least ELLIPSE_MIN_AXIS_RATIO of the major) passes this close to all its points.
ELLIPSE_PATH_TOLERANCE_CUBES = 0.03
ELLIPSE_MIN_VERTICES = 6
ELLIPSE_MIN_AXIS_RATIO = 0.05
#: Paths that are not one line or arc are split where they turn by more than this
#: (degrees), measured over CORNER_WINDOW_VERTICES vertices each side (45 against 60:
#: benchmarks/backend.py, docs/benchmarks.md).
CORNER_ANGLE_DEGREES = 45.0
CORNER_WINDOW_VERTICES = 2
#: A piece that is no single line or arc is fitted as a chain of lines and arcs when at most
#: this many pieces of at least SMOOTH_SPLIT_MIN_VERTICES vertices each cover it ...
#: (chosen on the predicted grids of the real val parts: docs/benchmarks.md, "Lines and arcs
#: as lines and arcs"; 4 / 5 / 10 degrees before)
SMOOTH_SPLIT_MAX_PIECES = 8
SMOOTH_SPLIT_MIN_VERTICES = 4
#: ... and consecutive pieces meet with tangents within this angle (degrees): a turn under
#: the corner angle (sharper ones were cut at corners already).
SMOOTH_SPLIT_G1_DEGREES = 30.0
#: A piece that is no line, arc or chain of them is cut around its straight stretches of at
#: least this many vertices (each vertex in a window of that many within half the line
#: tolerance of its chord), which are then fitted on their own: a long edge that runs into a
#: free-form bend is a line and a spline, not one spline (chosen on the predicted grids of
#: the real val parts against 12 / 16 / 24 and none, and half the tolerance against the
#: whole: docs/benchmarks.md, "Pieces, and straight stretches out of splines").
STRAIGHT_RUN_MIN_VERTICES = 20
#: On a network's grid (not exact), lines, arcs and full circles may stray this far (cube
#: edges) from the path's vertices (at least; LINE_FIT_TOLERANCE_CUBES,
#: ARC_FIT_TOLERANCE_CUBES and CIRCLE_MAX_DEVIATION_CUBES hold for exact points): the
#: predicted cube points wander by a fraction of a cube along a straight or circular edge,
#: more than their local scatter (``fit.pwl_noise``) says. The evaluation's own tolerance
#: (l / 2): 0.6 gave more lines and arcs, and lower recall; for loops, 0.5 against 0.4 made
#: 0.520 of the real val parts' circle length circles, not 0.493 (docs/benchmarks.md).
PREDICTED_FIT_TOLERANCE_CUBES = 0.5
#: A fitted B-spline may stray this far (cube edges) from the polyline of its path's points
#: (its segments); past it the fit takes fewer knots, or fits the polyline itself densely
#: sampled (``fit.splines``; docs/benchmarks.md, "Splines and junctions held to their
#: polyline").
SPLINE_MAX_DEVIATION_CUBES = 1.0

# ---------------------------------------------------------------- STEP (converters/step*.py)

#: Interior samples along an edge where the two faces' normals are compared for sharpness;
#: the dihedral is the largest angle over them.
STEP_SHARP_SAMPLES = 7
#: Resolution passed to BRepLProp_SLProps when computing face normals.
STEP_NORMAL_RESOLUTION = 1e-9
#: Tolerance (model units) of the B-spline approximation of OCC curve kinds with no exact
#: nerve_cad value (offset curves, hyperbolas...).
STEP_APPROX_TOLERANCE = 1e-6
#: A GeomConvert B-spline counts as exact when it is within this fraction of the curve's
#: size of OCC's curve at the same parameters (at STEP_CHECK_SAMPLES parameters).
STEP_EXACT_TOLERANCE_REL = 1e-9
STEP_CHECK_SAMPLES = 65
#: Pieces of a circle / ellipse split by OCC's STEP reader are joined when one's end
#: parameter meets the next one's start within this (radians, mod 2 pi).
STEP_SPLIT_PARAMETER_TOLERANCE = 1e-7
#: A shape whose faces meet along separate, coincident edges (faces written unsewn: every
#: edge has one face, so none has a dihedral) is sewn at this fraction of its diagonal,
#: and the sewn shape is used when it has fewer one-face edges (docs/sharpness.md).
STEP_SEW_TOLERANCE_REL = 1e-5
#: STEP surfaces are meshed with this chord deflection, as a fraction of the model's diagonal.
STEP_MESH_DEFLECTION_REL = 1e-3
#: A face BRepMesh leaves without a triangulation (e.g. a wire whose 2D polygon
#: self-intersects at a cusp) is meshed again alone, with the linear deflection times each
#: of these factors in turn, until one works.
STEP_MESH_RETRY_FACTORS = (2.0, 4.0, 8.0, 16.0)
#: Faces that still have no triangulation are left out when their total area is below this
#: fraction of the shape's area (else meshing fails).
STEP_MESH_SKIP_AREA_REL = 1e-4
#: STEP export: curve end points closer than this times the curves' bounding-box diagonal
#: share one vertex.
STEP_VERTEX_MERGE_REL = 1e-6

# ---------------------------------------------------------------- ABC files (converters/abc*.py)

#: Interior ``vert_parameters`` of many curves in the features YAML are this many times the
#: true parameter (the end values are right); converters/abc/yaml_read.py undoes it.
ABC_INTERIOR_PARAMETER_SCALE = 1000.0
#: The ABC writer's OBJ mesh (converters/abc/write_mesh.py; nerve_cad/data/synth.py checks a
#: part with the same mesher settings): linear deflection as a fraction of the
#: bounding-box diagonal, and angular deflection (radians).
ABC_MESH_DEFLECTION_FRACTION = 2e-3
ABC_MESH_ANGULAR_DEFLECTION = 0.35
#: Slack when testing whether a parameter lies in a curve's end range, relative to the
#: range's width (at least 1).
ABC_PARAMETER_RANGE_TOLERANCE = 1e-6
#: End parameters this close (radians) to 2 pi apart make a full circle / ellipse.
ABC_FULL_CIRCLE_TOLERANCE = 1e-6
#: STEP-vs-YAML agreement (converters/abc/agreement.py): a YAML curve lies on a STEP edge when
#: all its vertices are within this fraction of the model's bounding-box diagonal of it.
AGREEMENT_TOLERANCE_REL = 1e-4

# ---------------------------------------------------------------- figures

#: Roundtrip metrics are measured in the source's frame with this half-extent (the largest
#: side of the source's bounding box maps to [-1, 1]).
ROUNDTRIP_HALF_EXTENT = 1.0
#: Roundtrip default sampling step.
ROUNDTRIP_STEP_CUBES = 0.1
#: Roundtrip default recall/precision tolerance (l / 2).
ROUNDTRIP_TOLERANCE_CUBES = 0.5
#: Previews (nerve_cad/evaluation/preview.py): the point cloud is subsampled to at most this
#: many dots.
PREVIEW_MAX_POINTS = 20000
#: Previews: curves are sampled with step = bounding-box diagonal / this.
PREVIEW_STEP_DIVISOR = 400
