//! caaps-pg: skeleton, filled in by its issue.
