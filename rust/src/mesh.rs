//! Grid -> triangle mesh (in progress).
