"""The faces of dualstage: the command line and (for ``dualstage gui``) the Qt desktop application."""
