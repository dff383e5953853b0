"""Files in and out: input logs and tracker exports, results folders, input checks."""
