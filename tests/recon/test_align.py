import pytest
import torch

from geoadapt.geometry import depth_to_points, transform_points
from geoadapt.recon import GlobalAligner, global_align, make_pair_graph, stack_edges, synthetic_scene

SIZE = {"height": 16, "width": 24, "focal": 20.0}


def test_exact_pairs_are_recovered_exactly_by_the_initialisation():
    scene = synthetic_scene(5, make_pair_graph(5, "complete"), noise=0, pair_pose_noise=0, outlier_fraction=0,
                            **SIZE)
    rec = global_align(scene.edges, niter=0)
    errors = scene.errors(rec.world_from_cam, rec.depth, rec.focal, rec.points)
    assert errors["ate"] < 1e-4 and errors["rot_deg"] < 0.01
    assert errors["depth_abs_rel"] < 1e-4 and errors["focal_rel"] < 1e-4
    assert rec.init_loss < 1e-4


def test_noisy_pairs_recover_poses_depths_and_focal_to_tolerance():
    # 1 % depth noise, 0.01 rad pair pose error, 5 % outliers, per-pair random scale.
    scene = synthetic_scene(5, make_pair_graph(5, "complete"), seed=1, **SIZE)
    initial = global_align(scene.edges, niter=0)
    rec = global_align(scene.edges, niter=80)
    errors = scene.errors(rec.world_from_cam, rec.depth, rec.focal, rec.points)
    # Camera centres within 5 % of the path length (the point noise alone is about 1 % of a depth of 3, i.e.
    # 0.03 on a path of 0.6); the optimisation improves on the initialisation.
    assert errors["ate"] < 0.05, errors
    assert errors["points_rel"] < scene.errors(initial.world_from_cam, initial.depth, initial.focal,
                                               initial.points)["points_rel"]
    assert errors["rot_deg"] < 1.0, errors
    assert errors["depth_abs_rel"] < 0.02, errors
    assert errors["focal_rel"] < 0.03, errors
    assert rec.loss < rec.init_loss
    assert len(rec.loss_history) == 80


def test_reconstruction_is_self_consistent_and_in_camera_0_frame():
    scene = synthetic_scene(4, make_pair_graph(4, "swin-2"), seed=2, **SIZE)
    rec = global_align([vars(edge) for edge in scene.edges], niter=20, schedule="linear", shared_focal=True)
    assert rec.world_from_cam.shape == (4, 4, 4) and rec.depth.shape == (4, 16, 24) and rec.focal.shape == (4,)
    assert torch.allclose(rec.world_from_cam[0], torch.eye(4), atol=1e-5)
    assert torch.allclose(rec.focal, rec.focal[:1].expand(4))
    points = transform_points(rec.world_from_cam, depth_to_points(rec.depth, rec.intrinsics))
    assert torch.allclose(points, rec.points, atol=1e-4)
    rotation = rec.world_from_cam[:, :3, :3]
    assert torch.allclose(rotation @ rotation.transpose(1, 2), torch.eye(3).expand(4, 3, 3), atol=1e-5)
    assert rec.world_from_pair.shape == (len(rec.pairs), 4, 4) and (rec.pair_scale > 0).all()
    assert float(rec.pair_scale.log().mean().exp()) == pytest.approx(0.5, rel=1e-4)  # the scale gauge


def test_frames_that_are_never_a_first_view_are_placed_by_pnp():
    # A one-directional oneref graph: frames 1..4 only appear as view j, so their poses come from PnP.
    scene = synthetic_scene(5, make_pair_graph(5, "oneref-0", symmetrize=False), noise=0, pair_pose_noise=0,
                            outlier_fraction=0, **SIZE)
    rec = global_align(scene.edges, niter=0)
    errors = scene.errors(rec.world_from_cam, rec.depth, rec.focal, rec.points)
    assert errors["ate"] < 1e-3 and errors["rot_deg"] < 0.05 and errors["depth_abs_rel"] < 1e-3


def test_loss_gradients_are_finite_and_reach_every_parameter():
    scene = synthetic_scene(3, make_pair_graph(3, "complete"), noise=0, pair_pose_noise=0, outlier_fraction=0,
                            **SIZE)
    aligner = GlobalAligner(stack_edges(scene.edges))
    aligner().backward()
    for name, parameter in aligner.named_parameters():
        assert parameter.grad is not None and torch.isfinite(parameter.grad).all(), name


@pytest.mark.parametrize("options, message", [({"schedule": "step"}, "schedule"), ({"init": "random"}, "init"),
                                              ({"niter": -1}, "niter"), ({"lr": 0.0}, "lr"),
                                              ({"dist": "huber"}, "dist")])
def test_bad_options_are_explained(options, message):
    scene = synthetic_scene(3, make_pair_graph(3, "complete"), **SIZE)
    with pytest.raises(ValueError, match=message):
        global_align(scene.edges, **options)


def test_pair_residual_gradient_matches_finite_differences():
    from geoadapt.recon.align import _PairResidualLoss

    world = torch.randn(3, 3, 7, dtype=torch.double, requires_grad=True)
    similarity = torch.randn(4, 3, 4, dtype=torch.double, requires_grad=True)
    points, weight = torch.randn(8, 4, 7, dtype=torch.double), torch.rand(8, 7, dtype=torch.double)
    side_frame = torch.randint(0, 3, (8,))
    for l1 in (True, False):
        assert torch.autograd.gradcheck(lambda w, s: _PairResidualLoss.apply(w, s, points, weight, side_frame, l1),
                                        (world, similarity))


def test_one_step_runs_the_same_operations_whatever_the_number_of_edges():
    from torch.overrides import TorchFunctionMode

    class Count(TorchFunctionMode):
        calls = 0

        def __torch_function__(self, func, types, args=(), kwargs=None):
            Count.calls += 1
            return func(*args, **(kwargs or {}))

    counts = []
    for frames in (3, 6):  # 6 and 30 edges
        aligner = GlobalAligner(stack_edges(synthetic_scene(frames, make_pair_graph(frames, "complete"), **SIZE).edges))
        Count.calls = 0
        with Count():
            aligner().backward()
        counts.append(Count.calls)
    assert counts[0] == counts[1]  # vectorised: no Python loop over edges inside a step
