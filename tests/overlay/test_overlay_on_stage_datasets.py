"""render-overlay on datasets made by the ingest stages themselves (not the synthetic writer)."""

import pytest

from skelpipe.dataset import DatasetReader
from skelpipe.dataset.validate import validate
from skelpipe.stages.render_overlay import RenderOverlayConfig, assert_overlay_correct, run_render_overlay


@pytest.mark.parametrize("name", ["robot", "human"])
def test_overlay_on_stage_made_dataset(stage_datasets, name):
    root = stage_datasets[name]
    result = run_render_overlay(RenderOverlayConfig(root, quiet=True, workers=1))
    assert result.rendered == DatasetReader(root).num_episodes
    assert validate(root) == []
    report = assert_overlay_correct(root)
    assert min(report.psnr_y_db) >= 35.0
    again = run_render_overlay(RenderOverlayConfig(root, quiet=True, workers=1))
    assert again.rendered == 0 and again.skipped == result.rendered
