"""FMU wrappers of the softarm models, their shared FMI plumbing and the build."""
