//! Every key expression Prehend uses, in one place. See docs/protocol.md.

/// The default prefix; several deployments can share one Zenoh network with different prefixes.
pub const DEFAULT_PREFIX: &str = "prehend";

#[derive(Debug, Clone)]
pub struct Keys {
    prefix: String,
}

impl Default for Keys {
    fn default() -> Self {
        Self::new(DEFAULT_PREFIX)
    }
}

impl Keys {
    pub fn new(prefix: &str) -> Self {
        Self {
            prefix: prefix.trim_end_matches('/').to_string(),
        }
    }
    pub fn prefix(&self) -> &str {
        &self.prefix
    }
    /// GET lists experiments; GET with a spec payload submits one.
    pub fn experiments(&self) -> String {
        format!("{}/experiments", self.prefix)
    }
    /// Status of one experiment.
    pub fn experiment(&self, id: &str) -> String {
        format!("{}/experiments/{id}", self.prefix)
    }
    /// Matches every per-experiment queryable (status, results, cancel).
    pub fn experiment_any(&self) -> String {
        format!("{}/experiments/*/**", self.prefix)
    }
    pub fn experiment_status_any(&self) -> String {
        format!("{}/experiments/*", self.prefix)
    }
    pub fn progress(&self, id: &str) -> String {
        format!("{}/experiments/{id}/progress", self.prefix)
    }
    pub fn progress_any(&self) -> String {
        format!("{}/experiments/*/progress", self.prefix)
    }
    pub fn results(&self, id: &str) -> String {
        format!("{}/experiments/{id}/results", self.prefix)
    }
    /// Every curve point since the experiment started.
    pub fn curves(&self, id: &str) -> String {
        format!("{}/experiments/{id}/curves", self.prefix)
    }
    /// The experiment's report: tables and figures (`prehend report` renders them).
    pub fn experiment_report(&self, id: &str) -> String {
        format!("{}/experiments/{id}/report", self.prefix)
    }
    pub fn cancel(&self, id: &str) -> String {
        format!("{}/experiments/{id}/cancel", self.prefix)
    }
    pub fn lease(&self) -> String {
        format!("{}/work/lease", self.prefix)
    }
    pub fn report(&self) -> String {
        format!("{}/work/report", self.prefix)
    }
    /// Worker → coordinator: one versioned model snapshot a work item needs.
    pub fn work_model(&self) -> String {
        format!("{}/work/model", self.prefix)
    }
    /// Throughput and queue figures, published about once a second.
    pub fn stats(&self) -> String {
        format!("{}/stats", self.prefix)
    }
    /// The coordinator's health: unacknowledged reports and the store work running now.
    pub fn coordinator(&self) -> String {
        format!("{}/coordinator", self.prefix)
    }
    pub fn worker(&self, name: &str) -> String {
        format!("{}/workers/{name}", self.prefix)
    }
    pub fn workers_any(&self) -> String {
        format!("{}/workers/*", self.prefix)
    }
    pub fn model(&self, id: &str, model: &str) -> String {
        format!("{}/models/{id}/{model}", self.prefix)
    }
    pub fn models_any(&self) -> String {
        format!("{}/models/*/*", self.prefix)
    }
    pub fn policy(&self, id: &str, policy: &str) -> String {
        format!("{}/policies/{id}/{policy}", self.prefix)
    }
    pub fn policies_any(&self) -> String {
        format!("{}/policies/*/*", self.prefix)
    }

    /// Splits `<prefix>/<area>/<a>/<b>...` after the given area into its segments.
    pub fn segments_after<'a>(&self, key: &'a str, area: &str) -> Option<Vec<&'a str>> {
        let rest = key.strip_prefix(self.prefix.as_str())?.strip_prefix('/')?;
        let rest = rest.strip_prefix(area)?.strip_prefix('/')?;
        Some(rest.split('/').collect())
    }

    /// The worker name of a liveliness token key. A token key with wildcards
    /// (`prehend/workers/*`) names no worker: it overlaps every worker's token, so a peer that
    /// declared one could otherwise pose as all of them.
    pub fn worker_of<'a>(&self, key: &'a str) -> Option<&'a str> {
        match self.segments_after(key, "workers")?.as_slice() {
            [name] if valid_segment(name) => Some(name),
            _ => None,
        }
    }
}

/// A name usable as one key segment: non-empty, no `/`, no wildcards or Zenoh specials.
pub fn valid_segment(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 128
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_segments() {
        let k = Keys::new("lab/");
        assert_eq!(k.experiment("e1"), "lab/experiments/e1");
        assert_eq!(
            k.segments_after("lab/experiments/e1/cancel", "experiments"),
            Some(vec!["e1", "cancel"])
        );
        assert_eq!(k.worker_of("lab/workers/w-3"), Some("w-3"));
        assert_eq!(k.worker_of("other/workers/w-3"), None);
        assert_eq!(k.worker_of("lab/workers/*"), None);
        assert_eq!(k.worker_of("lab/workers/**"), None);
        assert!(valid_segment("w-1.a_b"));
        assert!(!valid_segment("a/b") && !valid_segment("*") && !valid_segment(""));
    }
}
