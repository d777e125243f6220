"""Claims of the paper, controller comparison, validation against MuJoCo."""
