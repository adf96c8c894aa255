"""The paper's experiments, reproduced in simulation (Fig. 7 and Fig. 9–11)."""
