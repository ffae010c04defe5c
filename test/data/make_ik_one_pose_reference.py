"""Write ``ik_one_pose_reference.npz``: one-pose IK answers of the pure-Python closed forms.

Run once with the code before the compiled kernels (commit 59111a1), from the repository
root: ``python test/data/make_ik_one_pose_reference.py``. For the UR5 and the Panda:
seeded random configurations inside the limits, their poses, and ``RobotModel.ik`` from
three seeds each (home, within 0.01 rad of the configuration, random); the file keeps
the poses, the seeds and the answers (``q``, ``solver``). ``test_core_ik.py`` checks that
the compiled kernels give the same answers.
"""

import pathlib

import numpy as np

from cp_ptp_planner.core.kinematics import RobotModel

POSES = 400


def main():
    """Compute the answers and write the file next to this script."""
    out = {}
    for name, seed in (('ur5', 71), ('panda', 72)):
        model = RobotModel.load(name)
        rng = np.random.default_rng(seed)
        Q = model.lower + rng.random((POSES, model.n_joints)) * (model.upper - model.lower)
        warm = np.clip(Q + rng.uniform(-0.01, 0.01, Q.shape), model.lower, model.upper)
        far = model.lower + rng.random(Q.shape) * (model.upper - model.lower)
        seeds = np.stack([np.broadcast_to(model.home, Q.shape), warm, far], axis=1)
        H = np.array([model.fk(q).homogeneous for q in Q])
        answers = np.full(seeds.shape, np.nan)
        analytic = np.zeros(seeds.shape[:2], dtype=bool)
        for k in range(POSES):
            for j in range(3):
                res = model.ik(H[k], seeds[k, j])
                if res.success:
                    answers[k, j] = res.q
                analytic[k, j] = res.solver == 'analytic'
        out[f'{name}_poses'] = H
        out[f'{name}_seeds'] = seeds
        out[f'{name}_q'] = answers
        out[f'{name}_analytic'] = analytic
    path = pathlib.Path(__file__).with_name('ik_one_pose_reference.npz')
    np.savez_compressed(path, **out)
    print(f'wrote {path}')


if __name__ == '__main__':
    main()
