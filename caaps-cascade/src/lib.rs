//! caaps-cascade: skeleton, filled in by its issue.
