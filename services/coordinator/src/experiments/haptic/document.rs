//! The report's tables and figures (placeholder until the generic document lands).

use prehend_learn::dynamic_model::ModelLibrary;
use prehend_protocol::haptic::HapticReport;
use prehend_protocol::report::Document;

pub fn document(report: &HapticReport, _library: &ModelLibrary) -> Document {
    Document {
        title: format!("haptic experiment, seed {}", report.seed),
        summary: None,
        blocks: Vec::new(),
    }
}
