"""Evaluation suites that regenerate the paper's tables on the shared mocap (``mocanet-anim evaluate``).

* :mod:`mocanet_anim.eval.retarget`: 2D-to-3D retargeting error (paper Table 2 protocol).
* :mod:`mocanet_anim.eval.clustering`: K-Means and ARI/AMI/homogeneity/completeness/V-measure
  (paper Table 1 protocol), in numpy/scipy.
* :mod:`mocanet_anim.eval.report`: the Markdown report (``docs/RESULTS.md``).
"""
