//! asset (in development)
pub struct Asset;
pub enum Format {}
pub enum ExportFormat {}
