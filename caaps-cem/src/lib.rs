//! caaps-cem: skeleton, filled in by its issue.
