//! The corrected shaft error model (error-model.md §1–§4, §6).

pub mod rot;
