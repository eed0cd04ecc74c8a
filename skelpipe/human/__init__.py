"""Human video -> metric 2.5-D hand keypoints: estimator plug-ins, hand tracks, the metric lift."""
