"""Fixed-step closed-loop simulation (compiled), the batch runner and reference solvers."""
