"""The ``dualstage`` command line. Headless commands never import Qt."""
