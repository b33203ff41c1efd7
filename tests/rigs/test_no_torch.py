"""The rig layer imports and runs with torch made unimportable."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def test_rigs_import_without_torch():
    code = textwrap.dedent(
        """
        import sys
        sys.modules["torch"] = None  # any "import torch" now raises ImportError
        import numpy as np
        import mocanet_anim.rigs as rigs
        rig = rigs.load_rig("mixamo")
        joints = np.broadcast_to(rigs.load_rig("canonical").canonical_rest_joints(), (2, 15, 3))
        anim = rigs.solve_ik(joints, rig)
        pos, rot = rigs.forward_kinematics(anim)
        assert pos.shape == (2, 65, 3)
        assert not any(m == "torch" or m.startswith("torch.") for m in sys.modules if sys.modules[m] is not None)
        print("ok")
        """
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"
