"""Evaluation suites that regenerate the paper's tables on the shared mocap (``mocanet-anim evaluate``).

* :mod:`mocanet_anim.eval.retarget`: 2D-to-3D retargeting error (paper Table 2 protocol), with the
  3DGT+IK lower bound, the supervised lifter baseline, the model and its ablations.
* :mod:`mocanet_anim.eval.bodies`: characters as BVH skeletons driven by another performer's joint
  rotations (the retargeting ground truth), and their rigs for the IK rows.
* :mod:`mocanet_anim.eval.lifter`: the VideoPose3D-style temporal-convolution 2D -> 3D lifter.
* :mod:`mocanet_anim.eval.clustering`: K-Means and ARI/AMI/homogeneity/completeness/V-measure
  (paper Table 1 protocol), in numpy/scipy.
* :mod:`mocanet_anim.eval.retrieval`: nearest-neighbour retrieval, precision@k.
* :mod:`mocanet_anim.eval.figures`: the clustering embedding and retrieval example PNGs.
* :mod:`mocanet_anim.eval.report`: the Markdown report (``docs/RESULTS.md``).
"""
