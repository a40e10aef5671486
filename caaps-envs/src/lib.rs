//! caaps-envs: skeleton, filled in by its issue.
