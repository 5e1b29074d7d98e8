//! [`MatchWindow`]: whether the policy's last episodes matched the reference, so a run can fit
//! the warm start again when the policy stops matching (the rig changed under it).

/// Whether the policy's last episodes matched the reference: a window of the most recent
/// `len` of them.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchWindow {
    matched: Vec<bool>,
    next: usize,
    filled: usize,
}

impl MatchWindow {
    /// A window over the last `len` episodes (0: it never fills).
    pub fn new(len: usize) -> Self {
        Self {
            matched: vec![false; len],
            next: 0,
            filled: 0,
        }
    }

    /// Records one policy episode.
    pub fn push(&mut self, matched: bool) {
        let len = self.matched.len();
        if let Some(slot) = self.matched.get_mut(self.next) {
            *slot = matched;
            self.next = (self.next + 1) % len;
            self.filled = (self.filled + 1).min(len);
        }
    }

    /// Share of the window's episodes that matched, once it is full.
    pub fn share(&self) -> Option<f64> {
        let len = self.matched.len();
        (len > 0 && self.filled == len)
            .then(|| self.matched.iter().filter(|&&m| m).count() as f64 / len as f64)
    }

    /// Forgets every episode.
    pub fn clear(&mut self) {
        self.next = 0;
        self.filled = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_has_a_share_only_once_full_and_forgets_the_oldest() {
        let mut sut = MatchWindow::new(4);
        for matched in [true, true, false] {
            sut.push(matched);
        }
        assert_eq!(sut.share(), None);
        sut.push(false);
        assert_eq!(sut.share(), Some(0.5));
        sut.push(false);
        sut.push(false);
        assert_eq!(sut.share(), Some(0.0));
        sut.clear();
        assert_eq!(sut.share(), None);
    }

    #[test]
    fn an_empty_window_never_fills() {
        let mut sut = MatchWindow::new(0);
        sut.push(true);
        assert_eq!(sut.share(), None);
    }
}
