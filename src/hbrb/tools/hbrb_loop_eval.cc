// hbrb_loop_eval: the same command as `hbrb_eval loops` (loop detection and
// place recognition of vocabularies on the shared real sequences).
#include "hbrb/eval/loop_eval_command.h"

int main(int argc, char** argv) {
  return hbrb::tools::LoopEvalMain("hbrb_loop_eval", argc, argv, 1);
}
