// pooled-code:P, the pooled rule run over what a LEARNED_SYMBOLS channel carries.
//
// Under symbols_after_sample every agent that sampled sends, in the symbol phase, only the level
// of the value it saw (L = EnvSpec::pooled_code_levels(), min(2^B, 64), bins of equal mass
// under N(mu / 2, sigma^2)); the symbol does not name the process. Each agent keeps a common
// view: the prior plus every level sent so far, its own included, each added to the process its
// sender sampled at that round. Every agent acts on the common view alone, as pooled:P acts on
// the pooled posterior: it samples its accessible process with the largest common weight, and
// stops when the common maximum reaches P, declaring the view's declaration. So on a channel
// that delivers every message the next round, all agents hold the same view, each knows which
// process every peer sampled without being told (it is the peer's argmax of that same view),
// and all stop at the same round: the whole alphabet goes to the sample, and the team plays
// pooled:P on samples quantized to L levels (B bits a round, where fusion-code needs B bits for
// the process and the level both).
//
// The code rests on that common knowledge. A lost or late message parts the views: the agent
// that missed it no longer knows what its peer samples, and reads later levels against the
// wrong process, with the confidence of a view that is no longer anybody's, so its declarations
// go wrong far more often than without messages at all. So it is refused on a scenario whose
// channel loses or delays messages: it is the reference for what B bits a round buy on a
// reliable channel. A round with nothing from a peer (a deployed team's lost message) adds
// nothing. The view is env/pooled_code_view.h's, which env.pooled_code_view also puts in an
// actor's observation, so a team can copy the rule.
#ifndef MARLA_POLICIES_POOLED_CODE_POLICY_H_
#define MARLA_POLICIES_POOLED_CODE_POLICY_H_

#include <memory>
#include <string>

#include "env/env_spec.h"
#include "evaluation/policy.h"

namespace marla {

// pooled-code:P with P already parsed. Throws PolicySpecError, naming the scenario, unless it
// has LEARNED_SYMBOLS with symbols_after_sample and a channel without loss or delay.
std::unique_ptr<TeamPolicy> MakePooledCodePolicy(const std::string& name, double p, const EnvSpec& spec);

}  // namespace marla

#endif  // MARLA_POLICIES_POOLED_CODE_POLICY_H_
