"""Task specification layer: the task-file format, its validation and the expression grammar."""
