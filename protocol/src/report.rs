//! Placeholder, replaced by the generic report document types.
use serde::{Deserialize, Serialize};
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Document { pub title: String, pub summary: Option<Table>, pub blocks: Vec<Block> }
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Block { Heading { level: u8, text: String }, Text(String), Table(Table) }
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table { pub caption: Option<String>, pub header: Vec<String>, pub rows: Vec<Vec<String>> }
