"""``load_model``'s input size: the size the model was trained at (``data.size`` read as ``fit_snippet`` reads it)."""

import pytest
import torch

from geoadapt.data.transforms import fit_snippet
from geoadapt.eval.loading import LoadedModel, load_model


def _load(toy_scene, tmp_path, size, **options):
    recipe = toy_scene.write_recipe(tmp_path / "recipe.yaml", size, **options.pop("data", {}))
    with pytest.warns(UserWarning, match="randomly initialised"):
        return load_model(recipe=recipe, device="cpu", **options)


def _trained_size(frame_size, size, patch_size):
    """The size ``fit_snippet`` (the training data path) gives a sample of ``frame_size``."""
    height, width = frame_size
    sample = {"images": torch.rand(1, 3, height, width), "K": torch.eye(3, dtype=torch.float64)[None]}
    return tuple(fit_snippet(sample, size, patch_size=patch_size)["images"].shape[-2:])


@pytest.mark.parametrize("frame_size", [(48, 64), (60, 80), (45, 70), (70, 45), (475, 475), (1080, 1350)])
def test_integer_recipe_size_is_the_longer_side_as_in_training(toy_scene, tmp_path, frame_size):
    loaded = _load(toy_scene, tmp_path, 64)
    assert loaded.image_size is None and loaded.long_side == 64
    size = loaded.input_size(frame_size)
    assert size == _trained_size(frame_size, 64, loaded.model.patch_size)
    assert max(size) == 64 and all(side % 16 == 0 for side in size)


def test_integer_recipe_size_keeps_a_4_by_3_aspect(toy_scene, tmp_path):
    loaded = _load(toy_scene, tmp_path, 64)
    assert loaded.input_size((48, 64)) == (48, 64) and loaded.input_size((480, 640)) == (48, 64)
    assert loaded.input_size((64, 48)) == (64, 48)


def test_the_recipe_patch_size_is_the_multiple_as_in_training(toy_scene, tmp_path):
    loaded = _load(toy_scene, tmp_path, 64, data={"patch_size": 32})
    assert loaded.input_size((45, 70)) == _trained_size((45, 70), 64, 32) == (32, 64)


def test_fixed_sizes_ignore_the_frames(toy_scene, tmp_path):
    loaded = _load(toy_scene, tmp_path, [48, 64])
    assert loaded.image_size == (48, 64) and loaded.input_size((475, 475)) == (48, 64)
    override = _load(toy_scene, tmp_path, 64, image_size=32)     # the caller's int stays a square
    assert override.image_size == (32, 32) and override.input_size((48, 64)) == (32, 32)


def test_frames_too_thin_for_one_patch_are_refused(toy_scene, tmp_path):
    loaded = _load(toy_scene, tmp_path, 64)
    with pytest.raises(ValueError, match=r"image height after resizing \(3\) cropped to the patch size must be a "
                                         r"positive multiple of 16, got 0"):
        loaded.input_size((10, 200))


def test_a_recipe_size_off_the_patch_grid_is_refused(toy_scene, tmp_path):
    recipe = toy_scene.write_recipe(tmp_path / "recipe.yaml", [48, 60])
    with pytest.raises(ValueError, match=r"data.size: \[48, 60\] has side 60, not a multiple of backbone "
                                         r"'dust3r_tiny''s patch size 16"):
        load_model(recipe=recipe, device="cpu")  # refused as the model is built (geoadapt.run.build_model)


def test_loaded_model_takes_at_most_one_size_rule():
    with pytest.raises(ValueError, match="at most one of image_size"):
        LoadedModel(model=torch.nn.Identity(), device=torch.device("cpu"), image_size=(32, 32), long_side=64,
                    description="both")


@pytest.mark.parametrize("frame_size", [(48, 64), (60, 80), (475, 475)])
def test_no_recipe_size_keeps_the_frames_own_size_as_in_training(toy_scene, tmp_path, frame_size):
    loaded = _load(toy_scene, tmp_path, None)
    assert loaded.image_size is None and loaded.long_side is None
    assert loaded.input_size(frame_size) == _trained_size(frame_size, None, loaded.model.patch_size)


def test_without_a_recipe_the_bundled_weights_run_at_their_training_size_and_others_at_224():
    bundled = load_model(backbone="dust3r_mini", pretrained="bundled", device="cpu")
    assert bundled.image_size == (128, 128) == tuple(bundled.model.config["img_size"])
    with pytest.warns(UserWarning, match="randomly initialised"):
        untrained = load_model(backbone="dust3r_mini", device="cpu")
    assert untrained.image_size == (224, 224)
    assert load_model(backbone="dust3r_mini", pretrained="bundled", image_size=64, device="cpu").image_size == (64, 64)


def test_a_run_folder_gives_the_model_that_trained_at_its_recipe_size(tmp_path):
    import geoadapt
    from geoadapt.run import build_model, save_run

    recipe = geoadapt.load_recipe("colonadapter_tiny", ["data.root=unused"])
    trained = build_model(recipe).eval()
    save_run(trained, recipe, tmp_path / "run")
    loaded = load_model(run=tmp_path / "run", device="cpu")
    assert loaded.image_size == (64, 64) and loaded.description.startswith(f"run {tmp_path / 'run'}")
    images = torch.rand(1, 2, 3, 64, 64)
    with torch.no_grad():
        assert torch.equal(loaded.model(images).points, trained(images).points)
    with pytest.raises(ValueError, match="names its own weights"):
        load_model(run=tmp_path / "run", adapters=tmp_path / "run" / "adapters.safetensors")
