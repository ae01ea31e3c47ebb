//! Sonar simulator (issue 6) — in progress.
