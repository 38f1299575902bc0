pub fn run(_s: &prehend_protocol::trial::SmokeSpec) -> Result<prehend_protocol::trial::SmokeOutcome, crate::TrialError> { todo!() }
