"""Controllers of one's own: a folder of them for the lab, and the sandbox each runs in."""
