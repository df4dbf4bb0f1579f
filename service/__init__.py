"""HTTP API, job queue, SDK and CLI of assembly-modes (docs/design.md section 4)."""
