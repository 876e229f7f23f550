"""Evaluation harness: reproduce the paper's experiments (issue 5).

Ground truth and execution components: :mod:`.ground_truth` (collision-free IK of grasps in the full scene),
:mod:`.motion` (OMPL RRT-Connect arm motions with coal collision checks), :mod:`.lift` (MuJoCo lift test with a
free-floating hand). Scenes, metrics, the CLI and the plots live in the other modules of this package.
"""
