"""Visualisation: Rerun recordings (``recording``), offscreen video (``video``) and the paper's figures
(``figures``)."""
