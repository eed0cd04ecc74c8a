"""render-overlay on datasets made by the ingest stages themselves (not the synthetic writer)."""

from skelpipe.dataset import DatasetReader
from skelpipe.dataset.validate import validate
from skelpipe.stages.render_overlay import RenderOverlayConfig, assert_overlay_correct, run


def test_overlay_on_lifted_human_dataset(human_dataset):
    result = run(RenderOverlayConfig(human_dataset, quiet=True, workers=1))
    assert result.rendered == DatasetReader(human_dataset).num_episodes
    assert validate(human_dataset) == []
    report = assert_overlay_correct(human_dataset)
    assert min(report.psnr_y_db) >= 35.0
    again = run(RenderOverlayConfig(human_dataset, quiet=True, workers=1))
    assert again.rendered == 0 and again.skipped == result.rendered
