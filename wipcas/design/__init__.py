"""Controller design from the model: pole placement and LQR gains (wipcas tune)."""
