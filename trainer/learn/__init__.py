"""What every algorithm shares so comparisons are fair: offline data and batches, the policy and
its fitter, the pure maths of the paper's equations, evaluation, metric logging and typed configs."""
