"""The one written batch schema: key names, dtypes and shapes shared by data, model, policy and envs.

Every training batch (robot or vision-language) and every inference tensordict uses these keys.
Shapes use ``B`` batch, ``C`` cameras, ``H``/``W`` image size, ``K`` objects, ``D_obj`` object-row
width, ``T_s`` proprio history length, ``D_s`` proprio width, ``L_p`` prefix text length, ``L_s``
suffix text length, ``H_a`` action horizon, ``D_a`` action width.

=============================  =======  ======================  ==============================================
key                            dtype    shape                   meaning
=============================  =======  ======================  ==============================================
``observation.images``         uint8    (B, C, 3, H, W)         current images I_t, cameras in ``CAMERAS`` order
``observation.ref_images``     uint8    (B, C, 3, H, W)         reference images I_ref (latest reasoning step)
``observation.objects``        float32  (B, K, D_obj)           object-centric rows at t (layout below)
``observation.ref_objects``    float32  (B, K, D_obj)           object rows at the reference frame
``observation.state``          float32  (B, T_s, D_s)           proprio, oldest first, last row = s_t
``observation.state_is_pad``   bool     (B,)                    optional: True where a sample has no proprio
                                                                (vision-language; masks the prefix's state token)
``prefix.tokens``              int64    (B, L_p)                [BOS] instruction, interaction, R [EOP]; PAD right
``prefix.mask``                bool     (B, L_p)                True on real prefix tokens
``suffix.tokens``              int64    (B, L_s)                decision token ([BOR]/[BOA]) then reasoning [EOS]
``suffix.mask``                bool     (B, L_s)                True on real suffix tokens
``target.decision``            int64    (B,)                    ``BOR``=1, ``BOA``=0, ``IGNORE``=-1 (unsupervised)
``target.reasoning_mask``      bool     (B, L_s)                True where suffix token j is a supervised target
                                                                (predicted from position j-1; j=0 is never)
``action``                     float32  (B, H_a, D_a)           action chunk a_t .. a_{t+H_a-1}
``action_is_pad``              bool     (B, H_a)                True past the episode end
``target.action_mask``         bool     (B,)                    supervise the flow-matching loss for this sample
``info.case``                  int64    (B,)                    supervision case id (``onetwovla.data.supervision``)
``info.action_frozen``         bool     (B,)                    chunk replaced by its first action (final segment)
``info.state_history_dropped`` bool     (B,)                    proprio history replaced by the current state
``info.episode``               int64    (B,)                    episode index (-1 for vision-language samples)
``info.frame``                 int64    (B,)                    frame index within the episode
``info.source``                int64    (B,)                    index of the dataset the sample came from
=============================  =======  ======================  ==============================================

Object rows (``observation.objects``): column ``OBJ_CATEGORY`` holds the integer category id of the
object in the catalogue as a float (0 = empty row), column ``OBJ_VISIBLE`` is 1.0 where the base camera
sees the object and 0.0 otherwise (then every other column of the row is zero: hidden progress must be
remembered), and columns ``OBJ_FEATURES:`` are continuous features (position, orientation, colour,
size, shape), defined by ``onetwovla.envs``.
"""

from __future__ import annotations

CAMERAS: tuple[str, ...] = ("base", "wrist")

# observations
IMAGES = "observation.images"
REF_IMAGES = "observation.ref_images"
OBJECTS = "observation.objects"
REF_OBJECTS = "observation.ref_objects"
STATE = "observation.state"
STATE_IS_PAD = "observation.state_is_pad"

# text
PREFIX_TOKENS = "prefix.tokens"
PREFIX_MASK = "prefix.mask"
SUFFIX_TOKENS = "suffix.tokens"
SUFFIX_MASK = "suffix.mask"

# targets
DECISION = "target.decision"
REASONING_MASK = "target.reasoning_mask"
ACTION = "action"
ACTION_IS_PAD = "action_is_pad"
ACTION_MASK = "target.action_mask"

# diagnostics
CASE = "info.case"
ACTION_FROZEN = "info.action_frozen"
STATE_HISTORY_DROPPED = "info.state_history_dropped"
EPISODE = "info.episode"
FRAME = "info.frame"
SOURCE = "info.source"

# decision labels
BOA = 0
BOR = 1
IGNORE = -1

# object-row layout
OBJ_CATEGORY = 0
OBJ_VISIBLE = 1
OBJ_FEATURES = 2

OBSERVATION_KEYS = (IMAGES, REF_IMAGES, OBJECTS, REF_OBJECTS, STATE)
TEXT_KEYS = (PREFIX_TOKENS, PREFIX_MASK, SUFFIX_TOKENS, SUFFIX_MASK)
TARGET_KEYS = (DECISION, REASONING_MASK, ACTION, ACTION_IS_PAD, ACTION_MASK)
INFO_KEYS = (CASE, ACTION_FROZEN, STATE_HISTORY_DROPPED, EPISODE, FRAME, SOURCE)
