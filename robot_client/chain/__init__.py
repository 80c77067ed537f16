"""Chain plumbing of a participant: crash-safe journal and block follower."""
