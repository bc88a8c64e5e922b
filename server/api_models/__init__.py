"""Every REST body and WebSocket message of the console's API: the single source (docs/API.md).

REST: request bodies end in `In`/`Body`, responses are `...View`. WebSocket: the
server sends `ServerMessage`s (each with a `type` literal, a per-connection
`seq` and the server's wall-clock `server_time`, so a page can show data age and
spot gaps); a client sends `ClientMessage`s. Both are discriminated unions on
`type`. Enum texts match the study record (migrations/m001) and FACT.

One module per resource (`common`: base class, enums, errors; `health`,
`study`, `proposals`, `robots`, `model_versions`; `ws_server`, `ws_client`);
import them from here: `from server.api_models import RobotView`.
"""

from server.api_models.common import (  # noqa: F401
    API_VERSION,
    ActionResult,
    ErrorCategory,
    ErrorView,
    ManualControl,
    Mode,
    ProposalStatus,
    Role,
    StageName,
)
from server.api_models.health import (  # noqa: F401
    ConfigView,
    HealthView,
    MeView,
    RobotHealth,
)
from server.api_models.model_versions import (  # noqa: F401
    ModelPathIn,
    ModelSwapIn,
    ModelVersionIn,
    ModelView,
    PersonaliseIn,
    RetrainIn,
    RetrainJobView,
    RetrainState,
)
from server.api_models.proposals import (  # noqa: F401
    ApproveIn,
    ClassifierView,
    DecisionView,
    PredictionView,
    ProposalView,
)
from server.api_models.robots import (  # noqa: F401
    CommandView,
    ControlIn,
    EstopView,
    LeaseIn,
    LeaseView,
    ManualPrimitiveIn,
    ModeIn,
    PolicySettingsIn,
    PolicyView,
    RobotStateView,
    RobotView,
)
from server.api_models.study import (  # noqa: F401
    AnnotationIn,
    AnnotationView,
    EpisodeView,
    ParticipantIn,
    ParticipantView,
    SessionIn,
    SessionView,
    StageIn,
    StageView,
)
from server.api_models.ws_client import (  # noqa: F401
    CLIENT_ADAPTER,
    AnnotateMsg,
    ApproveMsg,
    ClientMessage,
    ControlMsg,
    EstopMsg,
    EstopResetMsg,
    LeaseMsg,
    ManualMsg,
    PingMsg,
    RejectMsg,
    SetModeMsg,
    VetoMsg,
)
from server.api_models.ws_server import (  # noqa: F401
    SERVER_ADAPTER,
    AnnotationMsg,
    CommandMsg,
    DecisionMsg,
    EpisodeMsg,
    PongMsg,
    PoseMsg,
    PredictionMsg,
    ProposalMsg,
    ResultMsg,
    RobotMsg,
    RobotStateMsg,
    ServerMessage,
    SessionMsg,
    SnapshotMsg,
)
