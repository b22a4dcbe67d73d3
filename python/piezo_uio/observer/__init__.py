"""Observer design: the methods (uio / inverse / kalman), the observer file, the design report."""
