//! Native use without Python (in progress).
fn main() {}
