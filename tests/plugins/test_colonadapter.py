"""ColonAdapterObjective and SupervisedObjective end to end, with the tiny DUSt3R backbone."""

import pytest
import torch

import geoadapt
from geoadapt.geometry import axis_angle_to_matrix, se3_from_rotation_translation
from geoadapt.plugins.objectives import ColonAdapterConfig, ColonAdapterObjective, SupervisedObjective
from geoadapt.recipe import read_recipe_yaml
from geoadapt.registry import OBJECTIVES


def _tiny_options(tiny_encoder):
    return {f"{net}_options": {"encoder": dict(tiny_encoder)} for net in ("flow_net", "appearance_net", "pose_net")}


@pytest.fixture
def objective(tiny_encoder):
    return ColonAdapterObjective(**_tiny_options(tiny_encoder))


@pytest.fixture(scope="module")
def backbone():
    torch.manual_seed(0)
    return geoadapt.create_backbone("dust3r_tiny")


def _batch(plane_pair, images=None):
    pair = plane_pair()
    back = plane_pair(motion=(-0.02, 0.03, -0.01, -0.1, -0.05, -0.01))
    frames = torch.stack([back.image1, pair.image0, pair.image1], dim=1) if images is None else images
    return {"images": frames, "offsets": torch.tensor([[-1, 0, 1]])}


def test_phases_and_parameter_groups(objective, backbone):
    assert objective.phases == ("flow", "main")
    groups = objective.parameter_groups(backbone)
    assert set(groups) == {"flow", "main"}
    flow_ids = {id(p) for p in groups["flow"]}
    main_ids = {id(p) for p in groups["main"]}
    assert not flow_ids & main_ids
    assert flow_ids == {id(p) for p in objective.flow_net.parameters()}
    expected_main = {id(p) for module in (backbone, objective.appearance_net, objective.pose_net)
                     for p in module.parameters()}
    assert main_ids == expected_main


def _grad_owners(objective, backbone):
    owners = {}
    for name, module in (("backbone", backbone), ("flow", objective.flow_net),
                         ("appearance", objective.appearance_net), ("pose", objective.pose_net)):
        owners[name] = any(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in module.parameters())
    return owners


def _zero_grads(*modules):
    for module in modules:
        for p in module.parameters():
            p.grad = None


@pytest.mark.parametrize("phase, reached", [("flow", {"flow"}), ("main", {"backbone", "appearance", "pose"})])
def test_gradients_reach_exactly_the_phase_parameters(objective, backbone, plane_pair, phase, reached):
    _zero_grads(objective, backbone)
    loss, terms = objective(_batch(plane_pair), backbone, phase)
    loss.backward()
    owners = _grad_owners(objective, backbone)
    assert {name for name, has in owners.items() if has} == reached
    assert torch.isfinite(loss) and all(torch.isfinite(v) for v in terms.values())
    _zero_grads(objective, backbone)


def test_total_counts_each_target_group_once_with_its_weight(objective, backbone, plane_pair):
    _, terms = objective(_batch(plane_pair), backbone, "main")
    config = objective.config
    expected = (config.lambda_conf * terms["confidence_weighted"]
                + config.lambda_photo_centre * terms["photometric_centre"]
                + config.lambda_photo * terms["photometric_partner"]
                + config.appearance_constraint * terms["appearance_constraint"]
                + config.appearance_smoothness * terms["appearance_smoothness"]
                + config.depth_smoothness * terms["depth_smoothness"]
                + config.lambda_flow * terms["geometry_flow"] + config.lambda_pose * terms["geometry_pose"]
                + config.lambda_focal * terms["focal_consistency"])
    assert torch.allclose(terms["total"], expected, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("value", [1.0, 0.5])  # black frames: tests/contracts/test_losses.py
def test_all_terms_finite_on_saturated_and_constant_frames(objective, backbone, value):
    images = torch.full((1, 3, 3, 32, 32), value)
    batch = {"images": images, "offsets": torch.tensor([-1, 0, 1])}
    for phase in objective.phases:
        _zero_grads(objective, backbone)
        loss, terms = objective(batch, backbone, phase)
        loss.backward()
        assert torch.isfinite(loss), phase
        assert all(torch.isfinite(v) for v in terms.values()), {k: float(v) for k, v in terms.items()}
        for module in (backbone, objective):
            assert all(torch.isfinite(p.grad).all() for p in module.parameters() if p.grad is not None)
    _zero_grads(objective, backbone)


def test_the_recipe_objective_section_builds_it(tiny_encoder):
    section = dict(read_recipe_yaml("colonadapter")["objective"])
    name = section.pop("name")
    objective = OBJECTIVES.get(name)(**section, **_tiny_options(tiny_encoder))
    assert isinstance(objective, ColonAdapterObjective)
    assert objective.config.lambda_conf == 0.9 and objective.config.lambda_pose == 1.0
    assert ColonAdapterConfig() == ColonAdapterConfig(**{k: v for k, v in section.items()})


def test_bad_batches_and_configs_are_named(objective, backbone):
    images = torch.rand(1, 3, 3, 64, 64)
    with pytest.raises(ValueError, match="partner.*offset 1"):
        objective({"images": images, "offsets": torch.tensor([-2, 0, 2])}, backbone, "main")
    with pytest.raises(ValueError, match="3 distinct offsets"):
        objective({"images": images, "offsets": torch.tensor([0, 1])}, backbone, "main")
    with pytest.raises(ValueError, match="phase"):
        objective({"images": images}, backbone, "warmup")
    with pytest.raises(KeyError, match="images"):
        objective({"frames": images}, backbone, "main")
    with pytest.raises(ValueError, match="lambda_conf"):
        ColonAdapterConfig(lambda_conf=-1.0)
    with pytest.raises(TypeError):
        ColonAdapterConfig(lambda_cnf=0.9)


def test_a_users_own_pose_net_is_used(tiny_encoder, backbone, plane_pair):
    class FixedPose(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.motion = torch.nn.Parameter(torch.zeros(6))

        def forward(self, first, second):
            motion = self.motion.expand(first.shape[0], 6)
            return se3_from_rotation_translation(axis_angle_to_matrix(motion[:, :3]), motion[:, 3:])

    objective = ColonAdapterObjective(pose_net=FixedPose(), **_tiny_options(tiny_encoder))
    loss, _ = objective(_batch(plane_pair), backbone, "main")
    loss.backward()
    assert objective.pose_net.motion.grad is not None and float(objective.pose_net.motion.grad.abs().sum()) > 0
    _zero_grads(objective, backbone)


def test_supervised_objective_on_ground_truth(backbone, plane_pair):
    pair = plane_pair()
    from geoadapt.geometry import se3_inverse

    batch = {"images": torch.stack([pair.image0, pair.image1], 1),
             "depth": torch.stack([pair.depth0, pair.depth1], 1),
             "K": torch.stack([pair.K, pair.K], 1),
             "world_from_cam": torch.stack([torch.eye(4)[None], se3_inverse(pair.cam1_from_cam0)], 1)}
    objective = OBJECTIVES.get("conf_regr3d")()
    assert isinstance(objective, SupervisedObjective) and objective.phases == ("main",)
    loss, terms = objective(batch, backbone, "main")
    loss.backward()
    assert torch.isfinite(loss) and {"conf_loss_1", "conf_loss_2", "regr3d_1", "regr3d_2"} <= set(terms)
    assert any(p.grad is not None for p in backbone.parameters())
    _zero_grads(backbone)
    with pytest.raises(KeyError, match="depth"):
        objective({"images": batch["images"]}, backbone, "main")


def test_both_phases_run_on_collated_snippets_of_the_synthetic_colon(objective, backbone):
    import numpy as np
    from torch.utils.data import DataLoader

    from geoadapt.data import FrameSequence, SnippetDataset
    from geoadapt.data.synthetic import render_colon_sequence

    rendered = render_colon_sequence(0, 4, 32, 32)
    sequence = FrameSequence(name=rendered.name, frame_indices=np.arange(4), images=rendered.images,
                             image_size=(32, 32), K=rendered.K, depth=rendered.depth,
                             world_from_cam=rendered.world_from_cam)
    batch = next(iter(DataLoader(SnippetDataset([sequence], offsets=(-1, 0, 1)), batch_size=2)))
    assert batch["offsets"].shape == (2, 3)
    for phase in objective.phases:
        loss, terms = objective(batch, backbone, phase)
        loss.backward()
        assert torch.isfinite(loss) and all(torch.isfinite(v) for v in terms.values()), phase
    _zero_grads(objective, backbone)


class _Scene:
    """Three frames of the rendered plane with their exact depth; poses relative to frame 0."""

    def __init__(self, plane_pair):
        pair = plane_pair()
        back = plane_pair(motion=(-0.02, 0.03, -0.01, -0.1, -0.05, -0.01))  # frame -1 = back.image1
        self.images = [back.image1, pair.image0, pair.image1]
        self.depth = [back.depth1, pair.depth0, pair.depth1]
        self.cam_from_cam0 = [back.cam1_from_cam0, torch.eye(4)[None], pair.cam1_from_cam0]
        self.K = pair.K

    def index(self, image):
        return next(i for i, frame in enumerate(self.images) if torch.equal(frame[0], image))

    def points(self, i, j):
        """X^(i;j): frame i's points in frame j's camera."""
        from geoadapt.geometry import depth_to_points, se3_inverse, transform_points

        j_from_i = self.cam_from_cam0[j] @ se3_inverse(self.cam_from_cam0[i])
        return transform_points(j_from_i, depth_to_points(self.depth[i], self.K))


class _OraclePose(torch.nn.Module):
    """second_from_first of the scene, translation in the units of the normalised point maps."""

    def __init__(self, scene, factor, invert=False):
        super().__init__()
        self.scene, self.factor, self.invert = scene, factor, invert

    def forward(self, first, second):
        from geoadapt.geometry import se3_inverse

        transforms = []
        for a_image, b_image in zip(first, second):
            a, b = self.scene.index(a_image), self.scene.index(b_image)
            b_from_a = self.scene.cam_from_cam0[b] @ se3_inverse(self.scene.cam_from_cam0[a])
            b_from_a = se3_inverse(b_from_a) if self.invert else b_from_a.clone()
            b_from_a[:, :3, 3] /= self.factor
            transforms.append(b_from_a[0])
        return torch.stack(transforms)


class _Zeros(torch.nn.Module):
    def __init__(self, channels):
        super().__init__()
        self.channels = channels

    def forward(self, first, second):
        return [torch.zeros(first.shape[0], self.channels, *first.shape[-2:])]


def _true_scene(plane_pair):
    """``(scene, factor, batch)``: the scene, the mean point distance its forward pass is normalised by, and the
    snippet batch of its three frames."""
    from geoadapt.plugins.losses import mean_distance

    scene = _Scene(plane_pair)
    forward_points = torch.stack([scene.points(1, 1), scene.points(2, 1)], 1)
    factor = mean_distance(forward_points, forward_points[..., 2] > 0)
    return scene, factor, {"images": torch.stack(scene.images, 1), "offsets": torch.tensor([-1, 0, 1])}


def _scene_oracle(oracle_backbone, scene, focal_factor=1.0):
    """The shared oracle knowing the scene's three frames; ``focal_factor`` < 1 widens its point maps (x and y over
    the factor, the same depth), so that their Weiszfeld focal is ``focal_factor`` times the true one."""
    from geoadapt.geometry import se3_inverse

    K = scene.K.expand(3, 3, 3).clone()
    K[:, :2, :2] *= focal_factor
    return oracle_backbone(torch.cat(scene.images), torch.cat(scene.depth), K,
                           se3_inverse(torch.cat(scene.cam_from_cam0)))


def test_with_the_true_geometry_the_photometric_terms_vanish_and_a_wrong_pose_direction_is_caught(plane_pair,
                                                                                                 oracle_backbone):
    scene, factor, batch = _true_scene(plane_pair)
    results = {}
    for invert in (False, True):
        objective = ColonAdapterObjective(flow_net=_Zeros(2), appearance_net=_Zeros(3),
                                          pose_net=_OraclePose(scene, factor, invert=invert))
        _, results[invert] = objective(batch, _scene_oracle(oracle_backbone, scene), "main")
    true, wrong = results[False], results[True]
    assert float(true["photometric_centre"]) < 0.01 and float(true["photometric_partner"]) < 0.01
    assert float(true["geometry_pose"]) < 1e-4 and float(true["focal_consistency"]) < 1e-4
    assert float(wrong["photometric_centre"]) > 5 * float(true["photometric_centre"])
    assert float(wrong["photometric_partner"]) > 5 * float(true["photometric_partner"])
    assert float(wrong["geometry_pose"]) > 1e-2


def test_known_intrinsics_warp_with_the_batch_K_instead_of_the_point_maps_focal(plane_pair, oracle_backbone):
    from geoadapt.plugins.losses import mean_distance

    scene = _Scene(plane_pair)
    forward_points = torch.stack([scene.points(1, 1), scene.points(2, 1)], 1) * torch.tensor([2.0, 2.0, 1.0])
    factor = mean_distance(forward_points, forward_points[..., 2] > 0)
    batch = {"images": torch.stack(scene.images, 1), "offsets": torch.tensor([-1, 0, 1]),
             "K": torch.stack([scene.K] * 3, 1)}
    results = {}
    for known in (False, True):
        objective = ColonAdapterObjective(flow_net=_Zeros(2), appearance_net=_Zeros(3),
                                          pose_net=_OraclePose(scene, factor), known_intrinsics=known)
        _, results[known] = objective(batch, _scene_oracle(oracle_backbone, scene, focal_factor=0.5), "main")
    estimated, known = results[False], results[True]
    assert float(known["photometric_centre"]) < 0.01 and float(known["photometric_partner"]) < 0.01
    assert float(estimated["photometric_centre"]) > 5 * float(known["photometric_centre"])
    assert float(estimated["focal_centre"]) == pytest.approx(float(scene.K[0, 0, 0]) / 2, rel=1e-3)
    objective = ColonAdapterObjective(flow_net=_Zeros(2), appearance_net=_Zeros(3),
                                      pose_net=_OraclePose(scene, factor), known_intrinsics=True)
    with pytest.raises(KeyError, match=r"batch\['K'\]"):
        objective({key: value for key, value in batch.items() if key != "K"},
                  _scene_oracle(oracle_backbone, scene, focal_factor=0.5), "main")
    with pytest.raises(ValueError, match=r"batch\['K'\]"):
        objective({**batch, "K": scene.K}, _scene_oracle(oracle_backbone, scene, focal_factor=0.5), "main")


class _LearnedMotion(torch.nn.Module):
    """A pose net of one learnable 6-vector (axis-angle, translation), the same motion for every pair."""

    def __init__(self):
        super().__init__()
        self.motion = torch.nn.Parameter(torch.zeros(6))

    def forward(self, first, second):
        pose = se3_from_rotation_translation(axis_angle_to_matrix(self.motion[None, :3]), self.motion[None, 3:])
        return pose.expand(first.shape[0], 4, 4)


def test_pose_alignment_fits_the_motion_the_pose_net_misses_and_keeps_its_gradient(plane_pair, oracle_backbone):
    scene = _Scene(plane_pair)
    batch = {"images": torch.stack(scene.images, 1), "offsets": torch.tensor([-1, 0, 1])}
    results = {}
    for steps in ((), (60, 40)):
        pose_net = _LearnedMotion()
        objective = ColonAdapterObjective(flow_net=_Zeros(2), appearance_net=_Zeros(3), pose_net=pose_net,
                                          pose_alignment_steps=steps)
        loss, results[steps] = objective(batch, _scene_oracle(oracle_backbone, scene), "main")
        loss.backward()
        assert pose_net.motion.grad is not None and float(pose_net.motion.grad.abs().sum()) > 0
    plain, aligned = results[()], results[(60, 40)]
    for name in ("photometric_centre", "photometric_partner"):
        assert float(aligned[name]) < 0.3 * float(plain[name]), name
    with pytest.raises(ValueError, match="pose_alignment_steps"):
        ColonAdapterConfig(pose_alignment_steps=(10, -1))


def test_pose_alignment_can_start_the_backbone_pair_from_its_point_maps(plane_pair, oracle_backbone):
    scene, _, batch = _true_scene(plane_pair)
    results = {}
    for start in ("pose_net", "point_maps"):  # a learning rate too small to move: each start as it is
        pose_net = _LearnedMotion()
        objective = ColonAdapterObjective(flow_net=_Zeros(2), appearance_net=_Zeros(3), pose_net=pose_net,
                                          pose_alignment_steps=(1,), pose_alignment_lr=1e-9,
                                          pose_alignment_start=start)
        loss, results[start] = objective(batch, _scene_oracle(oracle_backbone, scene), "main")
        loss.backward()
        assert pose_net.motion.grad is not None and float(pose_net.motion.grad.abs().sum()) > 0
    # The oracle's point maps give the true pair pose: the pose term between the passes vanishes.
    assert float(results["point_maps"]["geometry_pose"]) < 1e-4 < float(results["pose_net"]["geometry_pose"])
    assert float(results["point_maps"]["photometric_centre"]) < float(results["pose_net"]["photometric_centre"])
    with pytest.raises(ValueError, match="pose_alignment_start"):
        ColonAdapterConfig(pose_alignment_steps=(5,), pose_alignment_start="identity")
    with pytest.raises(ValueError, match="needs pose_alignment_steps"):
        ColonAdapterConfig(pose_alignment_start="point_maps")


def test_pose_alignment_with_the_focal_reports_and_weights_the_fitted_focal(plane_pair, oracle_backbone):
    # Whether the fit finds the true focal is tested in test_pose_alignment.py; here, how the objective uses it.
    scene = _Scene(plane_pair)
    batch = {"images": torch.stack(scene.images, 1), "offsets": torch.tensor([-1, 0, 1])}
    losses, results = {}, {}
    for weight in (0.0, 0.5):
        objective = ColonAdapterObjective(flow_net=_Zeros(2), appearance_net=_Zeros(3), pose_net=_LearnedMotion(),
                                          pose_alignment_steps=(20, 10), pose_alignment_focal=True,
                                          lambda_focal_alignment=weight)
        losses[weight], results[weight] = objective(batch, _scene_oracle(oracle_backbone, scene, focal_factor=0.5),
                                                    "main")
    terms = results[0.5]
    assert float(terms["focal_fitted"]) != pytest.approx(float(terms["focal_centre"]), rel=1e-3)
    assert float(terms["focal_alignment"]) == pytest.approx(
        abs(float(torch.tensor(float(terms["focal_fitted"]) / float(terms["focal_centre"])).log())), rel=0.05)
    assert float((losses[0.5] - losses[0.0]).detach()) == pytest.approx(0.5 * float(terms["focal_alignment"]), rel=1e-3)
    for wrong in ({"pose_alignment_focal": True}, {"pose_alignment_steps": (5,), "lambda_focal_alignment": 0.1},
                  {"pose_alignment_steps": (5,), "pose_alignment_focal": True, "known_intrinsics": True}):
        with pytest.raises(ValueError, match="pose_alignment_focal|lambda_focal_alignment"):
            ColonAdapterConfig(**wrong)


def test_under_bfloat16_autocast_the_terms_stay_close_to_float32(objective, backbone, plane_pair):
    batch = _batch(lambda **motion: plane_pair(32, 32, **motion))  # bfloat16 is slow on CPU: small frames
    objective.eval()  # no BatchNorm statistics change between the two runs
    with torch.no_grad():
        _, reference = objective(batch, backbone, "main")
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss, terms = objective(batch, backbone, "main")
    objective.train()
    assert loss.dtype == torch.float32
    for name in ("photometric_centre", "photometric_partner", "geometry_pose", "focal_consistency"):
        assert abs(float(terms[name]) - float(reference[name])) <= 0.05 * abs(float(reference[name])) + 1e-3, name


def test_the_objective_runs_on_a_vggt_backbone(objective, plane_pair):
    model = geoadapt.create_backbone("vggt_tiny")
    pair, back = plane_pair(56, 56), plane_pair(56, 56, motion=(-0.02, 0.03, -0.01, -0.1, -0.05, -0.01))
    batch = {"images": torch.stack([back.image1, pair.image0, pair.image1], 1)}
    loss, terms = objective(batch, model, "main")
    loss.backward()
    assert torch.isfinite(loss) and all(torch.isfinite(v) for v in terms.values())
    # A random vggt_tiny puts every point behind the camera (z <= 0), so no pixel is valid and the gradients are
    # zero; the graph must still reach the backbone.
    assert any(p.grad is not None for p in model.parameters())
    _zero_grads(objective)
