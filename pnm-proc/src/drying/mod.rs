//! drying stage (being written).
