"""Custom objects the simulator cannot hold are refused by make_custom_task, with a
message that names the problem (kp_warp.tasks.validate)."""

import numpy as np
import pytest

from kp_warp.geometry import cloth_rest_positions, grid_faces, rope_rest_positions
from kp_warp.tasks import make_custom_task
from kp_warp.tasks.validate import check_custom_object

ROPE = rope_rest_positions(41)


def test_a_sane_rope_and_cloth_pass():
    check_custom_object(ROPE, ROPE + [0.0, 0.1, 0.0])
    cloth = cloth_rest_positions(5, 5)
    check_custom_object(cloth, cloth, grid_faces(5, 5), start_q=cloth)


def test_particles_at_one_point_are_refused():
    with pytest.raises(ValueError, match=r"rest_q has 40 zero-length edges/springs of 40 \(first: edge 0"):
        make_custom_task(np.zeros((41, 3)), np.zeros((41, 3)))


def test_one_zero_length_cloth_edge_is_named():
    q = cloth_rest_positions(4, 4)
    q[5] = q[6]                                   # particles 5 and 6 coincide
    with pytest.raises(ValueError, match=r"rest_q has 1 zero-length edges/springs .*particles 5 and 6"):
        check_custom_object(q, q, grid_faces(4, 4))


@pytest.mark.parametrize("scale, message", [
    (1e6, r"rest_q spans 5e\+05 m; a tabletop rope or cloth spans at most 10 m"),
    (1e-4, r"rest_q's edges are 1\.25e-06 m long \(median\).*at least 0\.0001 m"),
])
def test_absurd_scales_are_refused_naming_the_size(scale, message):
    with pytest.raises(ValueError, match=message):
        make_custom_task(ROPE * scale, ROPE * scale)


def test_a_goal_far_wider_than_the_rest_shape_is_refused():
    with pytest.raises(ValueError, match=r"goal_q spans 5e\+03 m"):
        make_custom_task(ROPE, ROPE * 1e4)


def test_start_shape_and_nonfinite_values_have_their_own_messages():
    with pytest.raises(ValueError, match=r"start_q must have shape \(41, 3\), got \(40, 3\)"):
        make_custom_task(ROPE, ROPE, start_q=ROPE[:40])
    bad = ROPE.copy()
    bad[7, 1] = np.inf
    bad[9, 0] = np.nan
    with pytest.raises(ValueError, match=r"start_q holds non-finite values \(NaN or inf\) at 2 particles; "
                                         r"the first is particle 7"):
        make_custom_task(ROPE, ROPE, start_q=bad)
