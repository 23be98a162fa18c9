"""LiDAR perception: the scan type, a simulated LDS-02 and the obstacle estimator."""
