//! Beier-Neely feature-line morph on (cylindrical) images (in progress).
