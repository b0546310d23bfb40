//! One progress-and-cancel type for every long step of the pipeline (fit, registration, transfer) and the
//! jobs that run them: a step reports `(stage, fraction)` and learns that it should stop through the same
//! value.

/// Where a [`Progress`] reports `(stage, fraction of the whole job)`.
type Report<'a> = &'a mut dyn FnMut(&str, f32);

/// How a long step reports how far it got and learns that it should stop.
///
/// A `Progress` covers a span of the whole job (all of it for [`Progress::new`]); fractions a step reports
/// are mapped into that span, so a job can hand a part of its progress to a sub-step with [`Progress::span`].
pub struct Progress<'a> {
    report: Option<Report<'a>>,
    cancel: Option<&'a dyn Fn() -> bool>,
    /// The part of the whole job this value covers, as fractions of it.
    span: (f32, f32),
}

/// The job was asked to stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("cancelled")]
pub struct Cancelled;

impl<'a> Progress<'a> {
    /// Reports to `report(stage, fraction of the whole job)`; `cancel()` returning true asks the step to stop.
    pub fn new(report: &'a mut dyn FnMut(&str, f32), cancel: &'a dyn Fn() -> bool) -> Progress<'a> {
        Progress { report: Some(report), cancel: Some(cancel), span: (0.0, 1.0) }
    }

    /// Reports nowhere and never cancels: for callers that only want the result.
    pub fn silent() -> Progress<'static> {
        Progress { report: None, cancel: None, span: (0.0, 1.0) }
    }

    /// The part `[lo, hi]` of this progress (fractions of it), for a sub-step whose own fractions run from 0
    /// to 1.
    pub fn span(&mut self, lo: f32, hi: f32) -> Progress<'_> {
        let (a, b) = self.span;
        Progress {
            report: self.report.as_mut().map(|r| &mut **r as &mut dyn FnMut(&str, f32)),
            cancel: self.cancel,
            span: (a + (b - a) * lo, a + (b - a) * hi),
        }
    }

    /// Reports `stage` at `fraction` (in [0, 1]) of this progress's span.
    pub fn report(&mut self, stage: &str, fraction: f32) {
        let (a, b) = self.span;
        if let Some(report) = self.report.as_mut() {
            report(stage, a + (b - a) * fraction.clamp(0.0, 1.0));
        }
    }

    /// True once the job was asked to stop.
    pub fn is_cancelled(&self) -> bool {
        self.cancel.is_some_and(|c| c())
    }

    /// Reports `stage` at `fraction`, then `Err(Cancelled)` when the job was asked to stop.
    pub fn step(&mut self, stage: &str, fraction: f32) -> Result<(), Cancelled> {
        self.report(stage, fraction);
        if self.is_cancelled() { Err(Cancelled) } else { Ok(()) }
    }

    /// `Err(Cancelled)` when the job was asked to stop, without reporting.
    pub fn check(&self) -> Result<(), Cancelled> {
        if self.is_cancelled() { Err(Cancelled) } else { Ok(()) }
    }
}

impl std::fmt::Debug for Progress<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Progress").field("span", &self.span).finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_map_into_the_whole_job_and_cancel_reaches_every_span() {
        let mut seen = Vec::new();
        let stop = std::cell::Cell::new(false);
        let cancel = || stop.get();
        let mut report = |stage: &str, f: f32| seen.push((stage.to_string(), f));
        let mut p = Progress::new(&mut report, &cancel);
        p.step("a", 0.5).unwrap();
        {
            let mut fit = p.span(0.2, 0.6);
            fit.step("fit", 0.5).unwrap();
            let mut inner = fit.span(0.5, 1.0);
            inner.report("pca", 0.0);
            stop.set(true);
            assert_eq!(inner.step("pca", 1.0), Err(Cancelled));
        }
        assert!(p.is_cancelled());
        let want = [("a", 0.5), ("fit", 0.4), ("pca", 0.4), ("pca", 0.6)];
        assert_eq!(seen.len(), want.len());
        for ((stage, f), (ws, wf)) in seen.iter().zip(want) {
            assert_eq!(stage, ws);
            assert!((f - wf).abs() < 1e-6, "{stage}: {f} for {wf}");
        }
        let mut quiet = Progress::silent();
        assert_eq!(quiet.step("x", 2.0), Ok(()));
    }
}
