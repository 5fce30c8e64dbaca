"""``benchmarks/backbone_speed.py``: every family plugs in (inputs, FLOPs on the meta device, frame counts), and a
short CPU run of the new families prints its figures and peak memory."""

import pytest


@pytest.fixture(scope="module")
def speed(load_benchmark):
    return load_benchmark("backbone_speed")


def test_every_family_has_inputs_flops_and_an_official_runner(speed):
    for family in ("dust3r", "vggt", "pi3", "mast3r"):
        assert family in speed.INPUT_BUILDERS and family in speed.META_FORWARDS
    assert set(speed.OFFICIAL_RUNNERS) == {"dust3r", "mast3r", "pi3"}
    assert speed.frames_of("mast3r", None) == [2] and speed.frames_of("pi3", [32, 8]) == [8, 32]
    with pytest.raises(ValueError, match="exactly 2 frames"):
        speed.frames_of("mast3r", [8])


def test_pi3_flops_grow_faster_than_the_views_from_global_attention(speed):
    two, eight = (speed.count_flops("pi3", frames, 224, 224) for frames in (2, 8))
    assert 4 * two < eight < 4.5 * two  # the full-size model on the meta device: no memory, no compute
    assert speed.count_flops("mast3r_vitl_512_catmlpdpt_metric", 2, 384, 512) > 2e12


def test_a_short_cpu_run_reports_speed_and_memory(speed, capsys):
    speed.main(["--preset", "pi3_tiny", "mast3r_tiny", "--size", "112", "--frames", "2", "--iters", "1",
                "--rounds", "1", "--threads", "1"])
    printed = capsys.readouterr().out
    assert "pi3_tiny 112x112 S=2" in printed and "mast3r_tiny 112x112 S=2" in printed
    assert printed.count("forward peak +") == 2 and "peak memory" in printed
