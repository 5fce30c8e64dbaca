"""The catmlp+dpt head's post-processing: unit descriptors and the descriptor confidence modes."""

import torch

from geoadapt.backbones.mast3r import LocalFeatureDPTHead, Mast3rConfig


def _raw(channels):
    torch.manual_seed(0)
    return torch.randn(1, channels, 4, 6)


def test_two_confs_gives_its_own_confidence_on_its_scale():
    head = LocalFeatureDPTHead(Mast3rConfig(enc_embed_dim=32, dec_embed_dim=32, enc_num_heads=2, dec_num_heads=2,
                                            dec_depth=10, output_mode="pts3d+desc8", two_confs=True,
                                            desc_conf_mode=("exp", 0, float("inf"))))
    raw = _raw(4 + 8 + 1)
    result = head.postprocess(raw)
    assert list(result) == ["pts3d", "conf", "desc", "desc_conf"]
    torch.testing.assert_close(result["desc"].norm(dim=-1), torch.ones(1, 4, 6))
    torch.testing.assert_close(result["desc"][0, 0, 0], torch.nn.functional.normalize(raw[0, 4:12, 0, 0], dim=0))
    torch.testing.assert_close(result["desc_conf"], raw[:, 12].exp())  # vmin 0: no +1
    torch.testing.assert_close(result["conf"], 1 + raw[:, 3].exp())


def test_one_conf_copies_the_point_confidence():
    head = LocalFeatureDPTHead(Mast3rConfig(enc_embed_dim=32, dec_embed_dim=32, enc_num_heads=2, dec_num_heads=2,
                                            dec_depth=10, output_mode="pts3d+desc8"))
    assert head.head_local_features.fc2.out_features == 8 * 16 * 16
    result = head.postprocess(_raw(4 + 8))
    assert torch.equal(result["desc_conf"], result["conf"]) and result["desc_conf"] is not result["conf"]
