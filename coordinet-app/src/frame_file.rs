//! Frame-sequence files (HELPER A).
