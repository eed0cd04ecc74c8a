"""3-D RoPE at float positions (skelwam_model/modeling/rope.py)."""

import torch

from skelwam_model.modeling.rope import apply_rope, band_sizes, keypoint_positions, rope_cos_sin, video_positions


def test_wan_band_split():
    assert band_sizes(128) == (44, 42, 42)
    assert band_sizes(32) == (12, 10, 10)


def test_rotation_is_relative_and_fractional_positions_interpolate():
    hd = 32
    q, k = torch.randn(1, 1, 1, hd, dtype=torch.float64), torch.randn(1, 1, 1, hd, dtype=torch.float64)

    def score(pq, pk):
        cq, sq = rope_cos_sin(torch.tensor([pq], dtype=torch.float64), hd, dtype=torch.float64)
        ck, sk = rope_cos_sin(torch.tensor([pk], dtype=torch.float64), hd, dtype=torch.float64)
        return (apply_rope(q, cq, sq) * apply_rope(k, ck, sk)).sum()

    # the score depends only on the position difference, also at fractional time positions
    torch.testing.assert_close(score([0.25, 1, 2], [0.0, 0, 0]), score([1.25, 3, 5], [1.0, 2, 3]))
    assert not torch.allclose(score([0.25, 0, 0], [0, 0, 0]), score([0.5, 0, 0], [0, 0, 0]))
    # norms are preserved
    c, s = rope_cos_sin(torch.tensor([[0.75, 3, 1]]), hd, dtype=torch.float64)
    torch.testing.assert_close(apply_rope(q, c, s).norm(), q.norm())


def test_keypoint_positions_are_quarter_latent_frames():
    pos = keypoint_positions(torch.arange(-3, 0))
    assert pos.shape == (6, 3)
    torch.testing.assert_close(pos[:, 0], torch.tensor([-0.75, -0.75, -0.5, -0.5, -0.25, -0.25],
                                                       dtype=torch.float64))
    assert (pos[:, 1:] == 0).all()
    assert keypoint_positions(torch.tensor([8]))[0, 0] == 2.0      # frame 4l sits on latent l
    video = video_positions(4, 2, 3)
    assert video.shape == (24, 3) and video[7].tolist() == [1.0, 0.0, 1.0]
