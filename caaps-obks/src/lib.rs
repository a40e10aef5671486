//! caaps-obks: skeleton, filled in by its issue.
