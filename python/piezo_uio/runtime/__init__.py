"""The compiled core's Python face: the plant and the estimator (front end + observer), batch calls."""
