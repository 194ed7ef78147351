"""``rip report``: one self-contained HTML page rendered from a chain's stored artefacts."""
