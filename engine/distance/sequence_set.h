// SequenceSet: the sequences an exact scan runs over, stored contiguously.
//
// Thread-safety: const methods may be called from many threads; add() and
// checked_add() need exclusive access. Views returned by view() and
// references from summary() stay valid until the next add.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/distance/distance.h"

namespace mocapdb::distance {

class SequenceSet {
 public:
  explicit SequenceSet(uint32_t dims);

  // Appends a copy of seq with its summary (summarize(seq, params)).
  // REQUIRES: checked_add would succeed (asserted in debug builds). Ids
  // should be unique: scans break distance ties by id.
  void add(uint64_t id, SeqView seq, SeqSummary summary);
  // As add(), but returns InvalidArgument (naming the id) instead of adding
  // when seq fails check_sequence, has the wrong dims, or the summary's
  // array sizes do not match the sequence (e.g. decoded from damaged bytes).
  Status checked_add(uint64_t id, SeqView seq, SeqSummary summary);
  void reserve(size_t sequences, size_t total_frames);

  uint32_t dims() const { return dims_; }
  size_t size() const { return ids_.size(); }
  SeqView view(size_t i) const {
    return SeqView{data_.data() + offsets_[i] * dims_, frames_[i], dims_};
  }
  uint64_t id(size_t i) const { return ids_[i]; }
  const SeqSummary& summary(size_t i) const { return summaries_[i]; }
  // Hints the cache to load sequence i's bookkeeping (offset, length,
  // summary header), what view(i) / summary(i) read before any data: the
  // first stage of prefetching a candidate visited out of order.
  void prefetch_entry(size_t i) const {
    __builtin_prefetch(&offsets_[i]);
    __builtin_prefetch(&frames_[i]);
    __builtin_prefetch(&summaries_[i]);
    __builtin_prefetch(reinterpret_cast<const char*>(&summaries_[i]) + sizeof(SeqSummary) - 1);
  }

 private:
  uint32_t dims_;
  std::vector<float> data_;       // all frames, row-major, back to back
  std::vector<size_t> offsets_;   // first frame of sequence i
  std::vector<uint32_t> frames_;
  std::vector<uint64_t> ids_;
  std::vector<SeqSummary> summaries_;
};

}  // namespace mocapdb::distance
