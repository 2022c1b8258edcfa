//! Triangle mesh -> cylindrical scan (in progress).
