"""Scientific studies: what the model and the identification can tell (see README.md here)."""
