#include "net/thread_tapes.h"

namespace racer {
namespace {

template <class S>
struct ThreadTapes {
  ad::Tape<S> gradient, evaluate;
};
template <class S>
ThreadTapes<S>& thread_tapes() {
  thread_local ThreadTapes<S> tapes;
  return tapes;
}

}  // namespace

template <class S>
ad::Tape<S>& thread_tape(TapeUse use) {
  auto& tapes = thread_tapes<S>();
  auto& tape = use == TapeUse::kGradient ? tapes.gradient : tapes.evaluate;
  tape.clear();
  return tape;
}
template ad::Tape<float>& thread_tape<float>(TapeUse);
template ad::Tape<double>& thread_tape<double>(TapeUse);

void release_thread_tapes() {
  thread_tapes<float>().gradient.release();
  thread_tapes<float>().evaluate.release();
  thread_tapes<double>().gradient.release();
  thread_tapes<double>().evaluate.release();
}

}  // namespace racer
