"""The evaluation reports: map quality on held-out worlds (``gridmerge eval quality``) and the label study
(``gridmerge eval labels``)."""
