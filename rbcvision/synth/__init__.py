"""Virtual experiments: simulated cells rendered as microscope recordings with truth."""
